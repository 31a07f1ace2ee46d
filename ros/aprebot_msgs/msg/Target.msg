# The engaged target (world frame W). p, v and distance_m are the state the tree acts on: the
# forecast horizon_s ahead when predicted; p_now, v_now and distance_now_m the state as measured
# at the tick.

int64 id                      # the track's id
string source                 # lidar or camera
float64[3] p                  # m
float64[3] v                  # m/s
float64 r                     # radius, m
float64 distance_m            # horizontal distance from the robot's base, m
bool has_measured             # p_now, v_now, distance_now_m, predicted and horizon_s are given
float64[3] p_now              # m
float64[3] v_now              # m/s
float64 distance_now_m        # m
bool predicted                # p and v are a forecast
float64 horizon_s             # how far ahead the forecast is, s (NaN: not forecast, or unknown)
