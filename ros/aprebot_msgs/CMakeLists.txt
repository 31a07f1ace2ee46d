cmake_minimum_required(VERSION 3.8)
project(aprebot_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CameraBox.msg"
  "msg/Cluster.msg"
  "msg/Decision.msg"
  "msg/ReflexPlan.msg"
  "msg/RobotState.msg"
  "msg/SkillCommand.msg"
  "msg/Target.msg"
  "msg/Tick.msg"
  "msg/Track.msg"
  "msg/TreeNode.msg"
  "msg/TreeStatus.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
