# SPDX-License-Identifier: Apache-2.0
"""tracker_node's ground plane: ``camera_info``, the ``ground.*`` mounting and tf to ground positions per frame.

With ``ground.enabled`` (read at start) the node subscribes, while active, ``sensor_msgs/CameraInfo`` on
``camera_info`` beside the image topic, as image_transport's camera subscriber does (``/cam/image_raw`` ->
``/cam/camera_info``; remapping ``image`` moves it too), with the image input's QoS (``image_reliability``, best
effort by default, so that a camera driver's best-effort publisher matches). Each track's foot point is mapped
through :class:`~cnn_fct_tracker.core.tracking.ground_plane.GroundProjector` onto the z = 0 plane of
``ground.frame_id``:

- ``ground.target_frame`` empty: the camera's pose is the mounting parameters; positions and velocities (the
  Kalman image velocity through the Jacobian) are in ``ground.frame_id``, relative to the robot.
- ``ground.target_frame`` set (``odom``, ``map``): in that frame at the image's stamp, the camera's pose from tf,
  the robot's own motion removed (:class:`~.ground_tf.TargetFrame`).

:meth:`GroundInput.problems` (on ``/diagnostics`` as WARN, see :class:`WithGroundProblems`): no usable camera_info
``ground.camera_info_timeout`` s after activation, naming the topic; a needed transform missing for longer than
``ground.tf_timeout``, naming the frames.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import KeyValue
from sensor_msgs.msg import CameraInfo

from ..core.detections import TrackKinematics
from ..core.tracking.ground_plane import (
    CameraIntrinsics,
    GroundEstimates,
    GroundProjector,
    MountingConfig,
    foot_point_from_kalman,
)
from ..node_parameters import GROUND_INPUT
from .ground_tf import TargetFrame
from .parameters import ConfigParameters, declare_table
from .qos import subscription_events


def camera_info_topic(image_topic: str) -> str:
    """Return the ``camera_info`` topic beside a resolved image topic (``/cam/image_raw`` -> ``/cam/camera_info``)."""
    return image_topic.rstrip("/").rsplit("/", 1)[0] + "/camera_info"


class GroundInput:
    """``camera_info`` + the ``ground.*`` parameters (+ tf) -> ground estimates; see the module docstring."""

    def __init__(self, node, image_topic: str, image_qos) -> None:
        self.node = node
        self.params = ConfigParameters(node, MountingConfig, prefix="ground.", on_change=self._on_mounting)
        self.p = declare_table(node, GROUND_INPUT)
        self.enabled = self.params.config.enabled  # read at start: it decides whether camera_info is subscribed
        self.topic, self.qos = camera_info_topic(image_topic), image_qos
        self.target = TargetFrame(node, self.p) if self.enabled and self.p["ground.target_frame"] else None
        self.intrinsics: CameraIntrinsics | None = None
        self.projector: GroundProjector | None = None
        self.subscription, self._camera_key, self._active_since, self._unusable = None, None, 0.0, ""

    def subscribe(self) -> list:
        """Subscribe ``camera_info`` (and tf) if ``ground.enabled``; return the subscriptions made."""
        if not self.enabled:
            return []
        self._active_since = time.monotonic()
        self.subscription = self.node.create_subscription(CameraInfo, self.topic, self._on_camera_info, self.qos,
                                                          event_callbacks=subscription_events(self.node, self.topic))
        return [self.subscription] + (self.target.subscribe() if self.target is not None else [])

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
            self._unusable = ""
        except ValueError as error:
            self.intrinsics, self._unusable = None, str(error)
            self.node.get_logger().warning(f"camera_info unusable, no ground positions: {error}")
        self._build(self.params.config)

    def _build(self, mounting: MountingConfig) -> None:
        usable = mounting.enabled and self.intrinsics is not None
        self.projector = GroundProjector(self.intrinsics, mounting) if usable else None

    def estimate(self, kinematics: TrackKinematics, header) -> GroundEstimates | None:
        """Ground estimates of every row at the detections' ``header`` (stamp, camera frame), or None while unknown."""
        if self.projector is None:
            return None
        foot = foot_point_from_kalman(kinematics.mean_xyah, kinematics.covariance)  # velocities per second already
        if self.target is None:
            return self.projector.project(*foot)
        return self.target.estimate(self.projector, foot, kinematics, header)

    def reset(self) -> None:
        """Forget the tracks' positions (the tracker was reset)."""
        if self.target is not None:
            self.target.motion.reset()

    def problems(self) -> list[str]:
        """Return what keeps ground positions from being right, one line each (empty: none, or not enabled)."""
        if not any(subscription is self.subscription for subscription in self.node.subscriptions):
            return []  # not subscribed (disabled, or inactive): nothing is missed
        missing = []
        waited = time.monotonic() - self._active_since
        if self.intrinsics is None and waited > self.p["ground.camera_info_timeout"]:
            missing.append(f"no usable camera_info on {self.topic} for {waited:.1f} s"
                           + (f" ({self._unusable})" if self._unusable else "") + ": no ground positions")
        return missing + (self.target.tf.problems() if self.target is not None else [])


class WithGroundProblems:
    """The node's ``/diagnostics`` publisher with :meth:`GroundInput.problems` added to its status: WARN at least.

    Whatever judged the status first (the health monitor) is kept: a higher level stays, the problems are appended
    to the message and given as the key ``ground_problems``.
    """

    def __init__(self, publisher, ground: GroundInput) -> None:
        self.publisher, self.ground = publisher, ground

    def publish(self, array) -> None:
        """Publish ``array`` (a ``DiagnosticArray``) with the ground problems of now added to its first status."""
        problems = self.ground.problems()
        if problems and array.status:
            status = array.status[0]
            level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)
            status.message = status.message + (": " if level == 0 else "; ") + "; ".join(problems)
            status.level = bytes([max(level, 1)])
            status.values = list(status.values) + [KeyValue(key="ground_problems", value="; ".join(problems))]
        self.publisher.publish(array)

    def __getattr__(self, name: str):
        return getattr(self.publisher, name)
