# SPDX-License-Identifier: Apache-2.0
"""What tracker_node publishes for each frame, in one place: the three track topics and the ground plane.

- ``~/tracks`` (``vision_msgs/Detection2DArray``): the reported tracks, for interoperability; ``id`` is
  the track ID, ``bbox`` the box, ``results[0].pose.pose.position`` the box centre in pixels (z = 0).
- ``~/tracked_objects`` (``cnn_fct_tracker_msgs/TrackedObjectArray``): every kept track with state, age,
  Kalman velocity and covariance, and its ground-plane position when the camera geometry is known.
- ``~/markers`` (``visualization_msgs/MarkerArray``, only built while someone subscribes): boxes, IDs and
  short trails for RViz / Foxglove; ``~/debug_image`` (the same drawn on the image, while someone subscribes).

Ground plane: with ``ground.enabled`` the node subscribes ``sensor_msgs/CameraInfo`` on ``camera_info``
beside the image topic, as image_transport's camera subscriber does (``/cam/image_raw`` ->
``/cam/camera_info``; remapping ``image`` moves it too), and maps each track's foot point through
:class:`~cnn_fct_tracker.core.tracking.ground_plane.GroundProjector` with the ``ground.*`` mounting parameters.
Until a usable camera_info arrives every object says ``ground_valid: false``.
"""

from __future__ import annotations

import uuid
from collections import deque

import numpy as np
from sensor_msgs.msg import CameraInfo, Image
from vision_msgs.msg import Detection2DArray
from visualization_msgs.msg import MarkerArray

from .. import ros_conversions as conv
from ..core.data.overlay import TrackPainter
from ..core.detections import TrackKinematics, TrackOutputs
from ..core.tracking.ground_plane import (
    CameraIntrinsics,
    GroundEstimates,
    GroundProjector,
    MountingConfig,
    foot_point_from_kalman,
)
from . import common

TRAIL_LENGTH = 30  # positions per trail: about a second at camera rate


class Trails:
    """The last :data:`TRAIL_LENGTH` positions of each reported track; a track not reported is forgotten."""

    def __init__(self) -> None:
        self._points: dict[int, deque] = {}

    def update(self, track_ids: np.ndarray, positions: np.ndarray, keep: np.ndarray) -> dict[int, np.ndarray]:
        """Add ``positions`` (K, 2) of ``track_ids`` where ``keep``; returns id -> (P, 2) trail, oldest first."""
        seen = set()
        for track_id, position, kept in zip(track_ids.tolist(), positions, keep):
            if kept and np.isfinite(position).all():
                self._points.setdefault(track_id, deque(maxlen=TRAIL_LENGTH)).append(position.copy())
                seen.add(track_id)
        for gone in set(self._points) - seen:
            del self._points[gone]
        return {track_id: np.array(points) for track_id, points in self._points.items()}

    def clear(self) -> None:
        """Forget every trail."""
        self._points.clear()


def camera_info_topic(image_topic: str) -> str:
    """Return the ``camera_info`` topic beside a resolved image topic (``/cam/image_raw`` -> ``/cam/camera_info``)."""
    return image_topic.rstrip("/").rsplit("/", 1)[0] + "/camera_info"


class GroundInput:
    """``camera_info`` + the ``ground.*`` parameters -> a projector (None until both are usable)."""

    def __init__(self, node, image_topic: str) -> None:
        self.node = node
        self.params = common.ConfigParameters(node, MountingConfig, prefix="ground.", on_change=self._on_mounting)
        self.intrinsics: CameraIntrinsics | None = None
        self.projector: GroundProjector | None = None
        self._camera_key = None
        if self.params.config.enabled:
            node.create_subscription(CameraInfo, camera_info_topic(image_topic), self._on_camera_info, 10)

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


class TrackPublishers:
    """The node's track outputs; :meth:`publish` once per answered detections message."""

    def __init__(self, node, classes: list[str], image_topic: str) -> None:
        self.node = node
        self.session = uuid.uuid4().hex  # (session, id) stays unique over node restarts
        self.labels = conv.ClassLabels(classes)
        self.tracks = common.link_publisher(node, Detection2DArray, "~/tracks", lifecycle=True)
        from cnn_fct_tracker_msgs.msg import TrackedObjectArray

        self.objects = node.create_lifecycle_publisher(TrackedObjectArray, "~/tracked_objects", common.output_qos())
        # Reliable, as RViz and Foxglove subscribe by default (a best-effort publisher would match neither).
        self.markers = node.create_lifecycle_publisher(MarkerArray, "~/markers", common.output_qos())
        self.debug = node.create_lifecycle_publisher(Image, "~/debug_image", common.output_qos())
        self.painter = TrackPainter()
        self.ground = GroundInput(node, image_topic)
        self.trails, self.ground_trails = Trails(), Trails()
        self.last = TrackKinematics.empty()

    def detections(self, msg: Detection2DArray, counters: dict[str, int]):
        """Read the detections, every label mapped to a class id; those the ``classes`` filter drops are counted."""
        detections = common.read_detections(self.node, msg, self.labels)
        kept = detections.class_ids >= 0
        if not kept.all():
            counters["filtered_class"] += int((~kept).sum())
            detections = detections.subset(kept)
        return detections

    @property
    def wants_debug(self) -> bool:
        """Someone watches the debug image (so the frame must be decoded)."""
        return self.debug.get_subscription_count() > 0

    def publish(self, tracks: TrackOutputs, kinematics: TrackKinematics | None, header, image: np.ndarray | None = None,
                image_header=None) -> None:
        """Publish one frame; ``kinematics`` None repeats the last frame's (a repeated stamp).

        ``image`` (BGR) with ``image_header``: also the debug image, when someone watches it.
        """
        kinematics = self.last if kinematics is None else kinematics
        self.last = kinematics
        names = self.labels.names
        self.tracks.publish(conv.tracks_to_msg(tracks, header, names))
        wants_objects, wants_markers = (publisher.get_subscription_count() > 0 for publisher in (self.objects,
                                                                                                  self.markers))
        ground = self.ground.estimate(kinematics) if wants_objects or wants_markers else None
        if wants_objects:  # built only for someone: a replay with no planner listening pays nothing
            self.objects.publish(conv.tracked_objects_msg(kinematics, header, self.session, names, ground))
        if wants_markers:
            boxes = kinematics.boxes_tlwh
            trails = self.trails.update(kinematics.track_ids, boxes[:, :2] + boxes[:, 2:] / 2.0, kinematics.reported)
            ground_trails = None if ground is None else self.ground_trails.update(
                kinematics.track_ids, ground.positions_xy, kinematics.reported & ground.valid)
            self.markers.publish(conv.markers_msg(kinematics, header, trails, names, ground,
                                                  ground_trails=ground_trails))
        if image is not None and self.wants_debug:
            drawn = self.painter.draw(image, tracks.track_ids, tracks.boxes_tlwh)
            self.debug.publish(conv.numpy_to_image(drawn, "bgr8", image_header))

    def reset(self) -> None:
        """Forget the trails, the painter's history and the last frame (the tracker was reset)."""
        self.trails.clear()
        self.ground_trails.clear()
        self.painter = TrackPainter()
        self.last = TrackKinematics.empty()
