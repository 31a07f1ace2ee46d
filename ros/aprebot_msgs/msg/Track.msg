# One tracked obstacle (world frame W).

int64 id                      # the track's id (a camera track refines the LiDAR track of its id)
string source                 # lidar or camera
float64[3] p                  # position, m
float64[3] v                  # velocity, m/s
float64 r                     # radius, m
string label                  # the camera's class label ("": none)
float64 threat                # the track's threat, 0..1 (NaN: unknown)
float64 ttc_s                 # its time to contact, s (NaN: unknown, or it never reaches the robot)
