# What the controller decided at one tick.

float64 t_s                   # the decision's time, s (robot clock)
string behaviour              # scan, track, reorient, retreat, reflex (or a baseline's own)
bool has_target               # target_id names the engaged track
int64 target_id
float64 threat_lidar          # T^L: the highest LiDAR threat
float64 threat                # T: the fused threat of the target
float64 beta                  # β: the blend towards evasion, 0..1
float64 yaw_rate              # rad/s, + counter-clockwise
float64[2] v_cmd              # vx, vy, m/s, body frame
SkillCommand[<=1] skill       # the evasive skill asked for this tick (empty: none)
ReflexPlan[<=1] reflex_plan   # the planning reflex's view this tick (empty: none)
