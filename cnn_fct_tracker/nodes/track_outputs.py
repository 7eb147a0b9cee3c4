# SPDX-License-Identifier: Apache-2.0
"""What tracker_node publishes for each frame, in one place: the track topics, with ground-plane positions.

- ``~/tracks`` (``vision_msgs/Detection2DArray``): the reported tracks in pixels, for interoperability; ``id`` is
  the track ID, ``bbox`` the box; ``results[0].pose`` is left empty (vision_msgs means a 3-D pose there).
- ``~/detections_3d`` (``vision_msgs/Detection3DArray``, while the camera geometry is known): the same reported
  tracks where they stand, ``id`` the track ID, ``results[0].pose`` the ground position with its covariance in
  the ground frame (``ground.target_frame``, else ``ground.frame_id``; the header's ``frame_id``), the image's stamp.
- ``~/tracked_objects`` (``cnn_fct_tracker_msgs/TrackedObjectArray``): every kept track with state, age,
  Kalman velocity and covariance, and its ground-plane position and velocity when the camera geometry is known.

A planner wanting where people are reads ``~/detections_3d`` (standard) or ``~/tracked_objects`` (with velocities
and track states); pixels are ``~/tracks``.
- ``~/markers`` (``visualization_msgs/MarkerArray``, only built while someone subscribes): boxes, IDs and
  short trails for RViz / Foxglove; ``~/debug_image`` (the same drawn on the image, while someone subscribes).

Ground-plane positions come from :class:`~.ground_input.GroundInput` (``ground.enabled``, ``camera_info``, tf with
``ground.target_frame``); until a usable camera_info arrives every object says ``ground_valid: false`` and
``~/detections_3d`` is silent (an empty array would say nobody is there).
"""

from __future__ import annotations

import uuid
from collections import deque

import numpy as np
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2DArray, Detection3DArray
from visualization_msgs.msg import MarkerArray

from .. import ros_conversions as conv
from ..core.data.overlay import TrackPainter
from ..core.detections import TrackKinematics, TrackOutputs
from .decoding import read_detections
from .ground_input import GroundInput, WithGroundProblems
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

    def __init__(self, node, classes: str, image) -> None:
        """``classes``: the ``classes`` parameter, a comma list of the labels tracked (empty: every label).

        ``image``: the node's image input (``image_input.ImageInput``): camera_info is beside it, with its QoS.
        """
        self.node = node
        self.session = uuid.uuid4().hex  # (session, id) stays unique over node restarts
        self.labels = conv.ClassLabels([c.strip() for c in classes.split(",") if c.strip()])
        self.tracks = link_publisher(node, Detection2DArray, "~/tracks", lifecycle=True)
        from cnn_fct_tracker_msgs.msg import TrackedObjectArray

        self.objects = node.create_lifecycle_publisher(TrackedObjectArray, "~/tracked_objects", output_qos())
        self.detections_3d = node.create_lifecycle_publisher(Detection3DArray, "~/detections_3d", output_qos())
        # Reliable, as RViz and Foxglove subscribe by default (a best-effort publisher would match neither).
        self.markers = node.create_lifecycle_publisher(MarkerArray, "~/markers", output_qos())
        self.debug = node.create_lifecycle_publisher(Image, "~/debug_image", output_qos())
        self.painter = TrackPainter()
        self.ground = GroundInput(node, image.base_topic, image.qos)
        self.trails, self.ground_trails, self.ground_frame = Trails(), Trails(), ""
        self.last = TrackKinematics.empty()

    def detections(self, msg: Detection2DArray, counters: dict[str, int]):
        """Read the detections, every label mapped to a class id; those the ``classes`` filter drops are counted."""
        detections = read_detections(self.node, msg, self.labels)
        kept = detections.class_ids >= 0
        if not kept.all():
            counters["filtered_class"] += int((~kept).sum())
            detections = detections.subset(kept)
        return detections

    def with_ground_problems(self, diagnostics_publisher) -> WithGroundProblems:
        """Return the node's ``/diagnostics`` publisher adding the ground input's problems (WARN naming them)."""
        return WithGroundProblems(diagnostics_publisher, self.ground)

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
        wants_objects, wants_markers, wants_3d = (publisher.get_subscription_count() > 0 for publisher in (
            self.objects, self.markers, self.detections_3d))
        # Built only for someone: a replay with no planner listening pays nothing.
        ground = self.ground.estimate(kinematics, header) if wants_objects or wants_markers or wants_3d else None
        if wants_objects:
            self.objects.publish(conv.tracked_objects_msg(kinematics, header, self.session, names, ground))
        if wants_3d and ground is not None:
            self.detections_3d.publish(conv.detections_3d_msg(kinematics, header, ground, names))
        if wants_markers:
            boxes = kinematics.boxes_tlwh
            trails = self.trails.update(kinematics.track_ids, boxes[:, :2] + boxes[:, 2:] / 2.0, kinematics.reported)
            if ground is not None and ground.frame_id != self.ground_frame:  # the frame changed (tf came or went)
                self.ground_trails.clear()
                self.ground_frame = ground.frame_id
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
        self.ground.reset()
        self.painter = TrackPainter()
        self.last = TrackKinematics.empty()
