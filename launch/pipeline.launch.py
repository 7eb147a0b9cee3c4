# SPDX-License-Identifier: Apache-2.0
"""segmentation_node -> detection_node -> tracker_node on a camera topic or a bag.

    ros2 launch cnn_fct_tracker pipeline.launch.py image:=/camera/image_raw namespace:=cam0
    ros2 launch cnn_fct_tracker pipeline.launch.py bag:=/path/to/bag use_sim_time:=true
    ros2 launch cnn_fct_tracker pipeline.launch.py localhost_only:=false domain_id:=7   # visible on the subnet

Two cameras: one launch per camera, each in its namespace, sharing one params file::

    ros2 launch cnn_fct_tracker pipeline.launch.py namespace:=cam0 image:=/cam0/image_raw params_file:=cams.yaml
    ros2 launch cnn_fct_tracker pipeline.launch.py namespace:=cam1 image:=/cam1/image_raw params_file:=cams.yaml

rcl matches a params file's keys against each node's fully qualified name (``/cam0/tracker_node``), so a plain
``tracker_node:`` key would not reach a namespaced node (it logs a warning saying so). The shipped file
(``cnn-fct params``) writes ``/**/tracker_node:``, which applies in every namespace; per-camera values go in
``/cam0/tracker_node:`` sections placed after it (a later section wins)::

    /**/tracker_node:
      ros__parameters: {max_age_seconds: 2.4, use_image: true}
    /cam1/tracker_node:
      ros__parameters: {max_age_seconds: 1.7}

With ``bag`` set, ``ros2 bag play`` replays it (looping off, publishing /clock). By default DDS discovery stays on
this machine (``localhost_only:=true`` sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for every launched process);
``domain_id`` sets ROS_DOMAIN_ID for them (default: the environment's, 0 if unset).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, SetEnvironmentVariable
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
    localhost_only = LaunchConfiguration("localhost_only")
    domain_id = LaunchConfiguration("domain_id")
    common = [params_file, {"use_sim_time": use_sim_time}]
    return LaunchDescription([
        DeclareLaunchArgument("image", default_value="/camera/image_raw", description="camera image topic"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the three nodes"),
        DeclareLaunchArgument("params_file", default_value=default_params, description="ROS 2 params file"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="use /clock (bags)"),
        DeclareLaunchArgument("bag", default_value="", description="rosbag2 folder to play (optional)"),
        DeclareLaunchArgument("localhost_only", default_value="true",
                              description="keep DDS discovery on this machine (false: as the environment says, the "
                                          "subnet by default)"),
        DeclareLaunchArgument("domain_id", default_value="",
                              description="ROS_DOMAIN_ID of the launched processes (empty: the environment's)"),
        # Set before any process starts: every process launched below inherits them.
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST", condition=IfCondition(localhost_only)),
        SetEnvironmentVariable("ROS_DOMAIN_ID", domain_id,
                               condition=IfCondition(PythonExpression(["'", domain_id, "' != ''"]))),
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
