# SPDX-License-Identifier: Apache-2.0
"""What tracker_node publishes for each frame, in one place: the track topics, with ground-plane positions.

- ``~/tracks`` (``vision_msgs/Detection2DArray``): the reported tracks, for interoperability; ``id`` is
  the track ID, ``bbox`` the box, ``results[0].pose.pose.position`` the box centre in pixels (z = 0).
- ``~/tracked_objects`` (``cnn_fct_tracker_msgs/TrackedObjectArray``): every kept track with state, age,
  Kalman velocity and covariance, and its ground-plane position when the camera geometry is known.
- ``~/markers`` (``visualization_msgs/MarkerArray``, only built while someone subscribes): boxes, IDs and
  short trails for RViz / Foxglove; ``~/debug_image`` (the same drawn on the image, while someone subscribes).

Ground-plane positions come from :class:`~.ground_input.GroundInput` (``ground.enabled``, ``camera_info``);
until a usable camera_info arrives every object says ``ground_valid: false``.
"""

from __future__ import annotations

import uuid
from collections import deque

import numpy as np
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2DArray
from visualization_msgs.msg import MarkerArray

from .. import ros_conversions as conv
from ..core.data.overlay import TrackPainter
from ..core.detections import TrackKinematics, TrackOutputs
from .decoding import read_detections
from .ground_input import GroundInput
from .qos import link_publisher, output_qos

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


class TrackPublishers:
    """The node's track outputs; :meth:`publish` once per answered detections message."""

    def __init__(self, node, classes: str, image_topic: str) -> None:
        """``classes``: the ``classes`` parameter, a comma list of the labels tracked (empty: every label)."""
        self.node = node
        self.session = uuid.uuid4().hex  # (session, id) stays unique over node restarts
        self.labels = conv.ClassLabels([c.strip() for c in classes.split(",") if c.strip()])
        self.tracks = link_publisher(node, Detection2DArray, "~/tracks", lifecycle=True)
        from cnn_fct_tracker_msgs.msg import TrackedObjectArray

        self.objects = node.create_lifecycle_publisher(TrackedObjectArray, "~/tracked_objects", output_qos())
        # Reliable, as RViz and Foxglove subscribe by default (a best-effort publisher would match neither).
        self.markers = node.create_lifecycle_publisher(MarkerArray, "~/markers", output_qos())
        self.debug = node.create_lifecycle_publisher(Image, "~/debug_image", output_qos())
        self.painter = TrackPainter()
        self.ground = GroundInput(node, image_topic)
        self.trails, self.ground_trails = Trails(), Trails()
        self.last = TrackKinematics.empty()

    def detections(self, msg: Detection2DArray, counters: dict[str, int]):
        """Read the detections, every label mapped to a class id; those the ``classes`` filter drops are counted."""
        detections = read_detections(self.node, msg, self.labels)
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

    def reset(self, reason: str) -> None:
        """Forget the trails, the painter's history and the last frame: the tracker was reset (logged: ``reason``)."""
        self.node.get_logger().info(f"tracker reset: {reason}")
        self.trails.clear()
        self.ground_trails.clear()
        self.painter = TrackPainter()
        self.last = TrackKinematics.empty()
