# SPDX-License-Identifier: Apache-2.0
"""segmentation_node -> detection_node -> tracker_node on a camera topic or a bag.

    ros2 launch cnn_fct_tracker pipeline.launch.py image:=/camera/image_raw namespace:=cam0
    ros2 launch cnn_fct_tracker pipeline.launch.py bag:=/path/to/bag use_sim_time:=true

With ``bag`` set, ``ros2 bag play`` replays it (looping off, publishing /clock).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = "cnn_fct_tracker"


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory(PACKAGE), "config", "pipeline.yaml")
    image = LaunchConfiguration("image")
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = LaunchConfiguration("use_sim_time")
    bag = LaunchConfiguration("bag")
    common = [params_file, {"use_sim_time": use_sim_time}]
    return LaunchDescription([
        DeclareLaunchArgument("image", default_value="/camera/image_raw", description="camera image topic"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the three nodes"),
        DeclareLaunchArgument("params_file", default_value=default_params, description="ROS 2 params file"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="use /clock (bags)"),
        DeclareLaunchArgument("bag", default_value="", description="rosbag2 folder to play (optional)"),
        ExecuteProcess(cmd=["ros2", "bag", "play", bag, "--clock"], output="screen",
                       condition=IfCondition(PythonExpression(["'", bag, "' != ''"]))),
        Node(package=PACKAGE, executable="segmentation_node", name="segmentation_node", namespace=namespace,
             parameters=common, remappings=[("image", image)], output="screen"),
        Node(package=PACKAGE, executable="detection_node", name="detection_node", namespace=namespace,
             parameters=common, remappings=[("image", image), ("regions", "segmentation_node/regions")],
             output="screen"),
        Node(package=PACKAGE, executable="tracker_node", name="tracker_node", namespace=namespace,
             parameters=common, remappings=[("image", image), ("detections", "detection_node/detections")],
             output="screen"),
    ])
