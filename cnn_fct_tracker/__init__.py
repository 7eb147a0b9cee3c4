# SPDX-License-Identifier: Apache-2.0
"""cnn_fct_tracker: multi-object tracking with the CNN-FCT method, as ROS 2 Jazzy nodes.

The ROS-free algorithms live in :mod:`cnn_fct_tracker.core`; message conversion in
:mod:`cnn_fct_tracker.ros_conversions`; the command line in :mod:`cnn_fct_tracker.cli`.
"""

__version__ = "0.1.0"
