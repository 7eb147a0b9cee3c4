# SPDX-License-Identifier: Apache-2.0
"""tracker_node's ground plane: ``camera_info`` and the ``ground.*`` mounting parameters to a projector.

With ``ground.enabled`` (read at start) the node subscribes, while active, ``sensor_msgs/CameraInfo`` on
``camera_info`` beside the image topic, as image_transport's camera subscriber does (``/cam/image_raw`` ->
``/cam/camera_info``; remapping ``image`` moves it too), and each track's foot point is mapped through
:class:`~cnn_fct_tracker.core.tracking.ground_plane.GroundProjector` with the mounting parameters.
"""

from __future__ import annotations

from sensor_msgs.msg import CameraInfo

from ..core.detections import TrackKinematics
from ..core.tracking.ground_plane import (
    CameraIntrinsics,
    GroundEstimates,
    GroundProjector,
    MountingConfig,
    foot_point_from_kalman,
)
from .parameters import ConfigParameters


def camera_info_topic(image_topic: str) -> str:
    """Return the ``camera_info`` topic beside a resolved image topic (``/cam/image_raw`` -> ``/cam/camera_info``)."""
    return image_topic.rstrip("/").rsplit("/", 1)[0] + "/camera_info"


class GroundInput:
    """``camera_info`` + the ``ground.*`` parameters -> a projector (None until both are usable)."""

    def __init__(self, node, image_topic: str) -> None:
        self.node = node
        self.params = ConfigParameters(node, MountingConfig, prefix="ground.", on_change=self._on_mounting)
        self.enabled = self.params.config.enabled  # read at start: it decides whether camera_info is subscribed
        self.topic = camera_info_topic(image_topic)
        self.intrinsics: CameraIntrinsics | None = None
        self.projector: GroundProjector | None = None
        self._camera_key = None

    def subscribe(self) -> list:
        """Subscribe ``camera_info`` if ``ground.enabled``; return the subscriptions made (none or one)."""
        return [self.node.create_subscription(CameraInfo, self.topic, self._on_camera_info, 10)] if self.enabled else []

    def _on_mounting(self, mounting: MountingConfig) -> None:
        if mounting.enabled and not self.params.config.enabled:
            raise ValueError("ground.enabled can only be set at start (it decides whether camera_info is subscribed)")
        self._build(mounting)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        key = (tuple(msg.k), tuple(msg.d), msg.distortion_model, msg.width, msg.height)
        if key == self._camera_key:
            return
        self._camera_key = key
        try:
            self.intrinsics = CameraIntrinsics.from_camera_info(msg.k, msg.d, msg.distortion_model, msg.width,
                                                                msg.height)
        except ValueError as error:
            self.intrinsics = None
            self.node.get_logger().warning(f"camera_info unusable, no ground positions: {error}")
        self._build(self.params.config)

    def _build(self, mounting: MountingConfig) -> None:
        usable = mounting.enabled and self.intrinsics is not None
        self.projector = GroundProjector(self.intrinsics, mounting) if usable else None

    def estimate(self, kinematics: TrackKinematics) -> GroundEstimates | None:
        """Ground estimates of every row, or None while the geometry is unknown."""
        if self.projector is None:
            return None
        foot_uv, foot_covariance, velocity_uv, velocity_covariance = foot_point_from_kalman(
            kinematics.mean_xyah, kinematics.covariance)  # velocities are already per second
        return self.projector.project(foot_uv, foot_covariance, velocity_uv, velocity_covariance)
