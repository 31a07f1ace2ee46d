"""The topics of a recording and their message types: the ROS 2 drivers' names for the sensors
(Livox ROS 2 driver, realsense-ros ≥ 4.54 aligned depth, a LIO node's odometry), ``/cmd_vel`` for
the command, and APREBot's own decision channel (``aprebot_msgs/msg/Tick``)."""

from __future__ import annotations

__all__ = ["LIDAR", "COLOR", "DEPTH", "CAMERA_INFO", "ODOM", "CMD", "TF", "TF_STATIC", "MASKS", "TICK",
           "ROS_TYPES", "SENSOR_TOPICS", "TICK_TYPE"]

LIDAR = "/livox/lidar"
COLOR = "/camera/camera/color/image_raw"
DEPTH = "/camera/camera/aligned_depth_to_color/image_raw"
CAMERA_INFO = "/camera/camera/color/camera_info"
ODOM = "/Odometry"
CMD = "/cmd_vel"
TF = "/tf"
TF_STATIC = "/tf_static"
MASKS = "/aprebot/camera/masks"
TICK = "/aprebot/tick"
#: the message type of TICK (:mod:`aprebot.record.tick_msg`; recordings of tick format 1 and 2: JSON)
TICK_TYPE = "aprebot_msgs/msg/Tick"

#: topic → ROS 2 message type (CDR-encoded in the file)
ROS_TYPES = {
    LIDAR: "sensor_msgs/msg/PointCloud2",
    COLOR: "sensor_msgs/msg/Image",
    DEPTH: "sensor_msgs/msg/Image",
    CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    ODOM: "nav_msgs/msg/Odometry",
    CMD: "geometry_msgs/msg/Twist",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    MASKS: "sensor_msgs/msg/Image",
}

#: the inputs replay reads, by role (a real bag may name them otherwise: ``aprebot replay --topic``)
SENSOR_TOPICS = {"lidar": LIDAR, "color": COLOR, "depth": DEPTH, "camera_info": CAMERA_INFO, "odom": ODOM}
