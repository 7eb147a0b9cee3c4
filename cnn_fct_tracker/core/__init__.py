# SPDX-License-Identifier: Apache-2.0
"""ROS-free core of cnn_fct_tracker: numpy, OpenCV and scipy only, no message types.

Nothing in this package may import rclpy or any ROS message package; a test enforces it.
"""
