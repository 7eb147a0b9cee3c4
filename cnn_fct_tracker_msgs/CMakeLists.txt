# The tracker's output messages. On a real Jazzy install colcon builds this package beside
# cnn_fct_tracker (see the README); in a PyPI venv scripts/build_interfaces.sh builds it.
cmake_minimum_required(VERSION 3.16)
project(cnn_fct_tracker_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(vision_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TrackedObject.msg"
  "msg/TrackedObjectArray.msg"
  DEPENDENCIES std_msgs geometry_msgs vision_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
