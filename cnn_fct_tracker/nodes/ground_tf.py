# SPDX-License-Identifier: Apache-2.0
"""tracker_node's ``ground.target_frame``: ground estimates in a world frame (``odom``, ``map``) at the image's stamp.

Per frame, at the stamp of the image the detections are for:

1. the camera's pose in ``ground.frame_id`` is tf's ``ground.frame_id <- <the image's frame_id>`` (an optical
   frame, z forward, as REP-103 and image drivers name it); where tf has no such transform, the ``ground.*``
   mounting parameters (logged once per frame id) — the fallback when no tf arrives for the camera;
2. the foot points are projected onto the z = 0 plane of ``ground.frame_id`` (the floor under the robot);
3. the estimates are carried into ``target_frame`` with tf's ``target_frame <- ground.frame_id`` by
   :class:`~cnn_fct_tracker.core.tracking.ground_motion.GroundMotion`: positions and covariances in that frame, the
   robot's own motion removed, velocities from each track's positions in that frame (the module's docstring says
   why not from the Kalman image velocity alone). While that transform is missing the estimates stay in
   ``ground.frame_id`` (their ``frame_id`` says so) and, after ``ground.tf_timeout``, ``/diagnostics`` warns
   naming the frames. The camera's transform is warned about only once tf has had it (before that the mounting
   is the configuration, not a fault).
"""

from __future__ import annotations

import numpy as np

from .. import ros_conversions as conv
from ..core.detections import TrackKinematics
from ..core.tracking.ground_motion import GroundMotion
from ..core.tracking.ground_plane import GroundEstimates, GroundProjector
from .tf_input import TfInput

#: Seconds back from the image's stamp at which the base frame's pose is looked up again, for its own velocity
#: (the chain rule of young tracks).
FRAME_VELOCITY_STEP = 0.1


class TargetFrame:
    """tf + :class:`GroundMotion` for ``ground.target_frame``; ``p`` holds the ``GROUND_INPUT`` parameters' values."""

    def __init__(self, node, p: dict) -> None:
        self.node = node
        self.frame_id = p["ground.target_frame"].strip("/")
        if not self.frame_id or any(c.isspace() for c in self.frame_id):
            raise ValueError(f"{node.get_name()}: parameter ground.target_frame must be a frame name without spaces, "
                             f"got {p['ground.target_frame']!r}")
        self.tf = TfInput(node, p["ground.tf_tolerance"], p["ground.tf_timeout"])
        self.motion = GroundMotion(p["ground.velocity_window"])
        self.output_frame = ""  # the frame of the last estimates (target_frame, or the base frame as the fallback)
        self._mounting_logged: set[str] = set()

    def subscribe(self) -> list:
        """Start listening to tf (on activation: failures from before do not count)."""
        self.tf.watch.clear()
        return self.tf.subscribe()

    def estimate(self, projector: GroundProjector, foot: tuple[np.ndarray, ...], kinematics: TrackKinematics,
                 header) -> GroundEstimates:
        """Project ``foot`` (``foot_point_from_kalman``'s four arrays) for the detections' ``header``; see above."""
        stamp, base_frame, camera = conv.stamp_to_ns(header.stamp), projector.mounting.frame_id, header.frame_id
        pose = self.tf.lookup(base_frame, camera, stamp, watched=False) if camera else None
        if pose is None and camera not in self._mounting_logged:
            self._mounting_logged.add(camera)
            self.node.get_logger().info(f"camera pose from the ground.* mounting: tf has no {base_frame} <- "
                                        f"{camera or '(the image has no frame_id)'} (yet)")
        if pose is not None:
            projector = GroundProjector(projector.intrinsics, projector.mounting, pose)
        base = projector.project(*foot)
        world = self.tf.lookup(self.frame_id, base_frame, stamp)
        frame = base_frame if world is None else self.frame_id
        if frame != self.output_frame:  # positions in another frame: the velocities' history is void
            self.motion.reset()
            self.output_frame = frame
        if world is None:
            return base
        before = self.tf.peek(self.frame_id, base_frame, stamp - int(FRAME_VELOCITY_STEP * 1e9))
        return self.motion.carry(base, kinematics.track_ids, kinematics.seconds_since_update == 0, stamp, world,
                                 self.frame_id, before, FRAME_VELOCITY_STEP)
