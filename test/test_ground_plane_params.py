# SPDX-License-Identifier: Apache-2.0
"""The ground-plane stage's config as ROS parameters and its intrinsics from a real CameraInfo message.

Kept apart from test_ground_plane.py so that the core tests stay in ``make test-quick`` (no ROS).
"""

from __future__ import annotations

import math

import numpy as np
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo

from cnn_fct_tracker.core.tracking.ground_plane import CameraIntrinsics, GroundProjector, MountingConfig
from cnn_fct_tracker.nodes.parameters import ConfigParameters

#: Camera 1.5 m up looking straight ahead along +x (optical z = base x, x = -y, y = -z).
LEVEL = [0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.5, 0.0, 0.0, 0.0, 1.0]


def test_mounting_parameters_declare_set_and_refuse_by_field(context):
    node = rclpy.create_node("ground_params", context=context,
                             parameter_overrides=[Parameter("ground.pitch_deg", value=12.0)])
    try:
        parameters = ConfigParameters(node, MountingConfig, prefix="ground.")
        assert node.get_parameter("ground.transform").type_ == Parameter.Type.DOUBLE_ARRAY
        assert parameters.config.pitch_deg == 12.0 and not parameters.config.uses_transform
        assert node.set_parameters([Parameter("ground.transform", value=LEVEL)])[0].successful
        assert parameters.config.uses_transform
        np.testing.assert_allclose(parameters.config.base_T_optical(),
                                   MountingConfig(height_m=1.5).base_T_optical(), atol=1e-12)
        below = list(LEVEL)
        below[11] = -0.2
        result = node.set_parameters([Parameter("ground.transform", value=below)])[0]
        assert not result.successful and "MountingConfig.transform" in result.reason, result
        assert parameters.config.transform[11] == 1.5
    finally:
        node.destroy_node()


def test_intrinsics_from_a_camera_info_message():
    message = CameraInfo(width=640, height=480, distortion_model="plumb_bob",
                         k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0], d=[-0.1, 0.02, 0.0, 0.0, 0.0])
    intrinsics = CameraIntrinsics.from_camera_info(message.k, message.d, message.distortion_model, message.width,
                                                   message.height)
    estimates = GroundProjector(intrinsics, MountingConfig(height_m=2.0, pitch_deg=20.0)).project([[320.0, 240.0]])
    np.testing.assert_allclose(estimates.positions_xy, [[2.0 / math.tan(math.radians(20.0)), 0.0]], atol=1e-9)
