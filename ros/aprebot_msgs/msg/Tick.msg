# One control tick of APREBot (topic /aprebot/tick): what the robot consumed, what perception
# saw and what the controller decided. World frame W (the odometry frame), SI units (m, m/s,
# rad, s). A float64 that is NaN is unknown or absent; a [<=1] sequence is an optional value.

std_msgs/Header header        # stamp: the tick on the robot clock; frame_id: the world frame (odom)
float64 t_s                   # the tick on the robot clock, s (exact)

# the exact stamps (s) of the frames the tick consumed; NaN: none of that kind this tick
float64 odom_stamp_s
float64 lidar_stamp_s
float64 rgbd_stamp_s

bool skill_before             # an evasive skill owned the legs before the command was sent
bool skill_after              # and after it
string skill_started          # the skill the command started this tick ("": none)

RobotState[<=1] robot         # the robot as perception saw it (empty: no perception frame)
Decision decision             # what the controller decided
float64[3] command            # the command sent: vx, vy (m/s, body frame), yaw rate (rad/s)
Target[<=1] target            # the engaged target (empty: none)
Track[] tracks                # every LiDAR and camera track

bool has_clusters             # the tick processed a LiDAR frame: clusters are its clusters
Cluster[] clusters
bool has_camera               # the tick processed an RGB-D frame: camera holds its tracked boxes
CameraBox[] camera

TreeStatus[<=1] tree          # the status of every node of the behaviour tree (empty: no tree)
