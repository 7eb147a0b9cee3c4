# The message of tf2_msgs (ROS 2 Jazzy) that /tf and /tf_static carry, field for field (same type hash).
# Built only where no tf2_msgs package is installed (a PyPI-only venv); the real package's TF2Error,
# FrameGraph and LookupTransform are not needed here. COLCON_IGNORE in the parent folder keeps colcon
# on a real Jazzy install away.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
