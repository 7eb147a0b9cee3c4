# SPDX-License-Identifier: Apache-2.0
"""tracker_node's transforms: tf2_ros where it is installed, else ``/tf`` and ``/tf_static`` read into a core buffer.

With tf2_ros (a Jazzy install) a ``tf2_ros.Buffer`` + ``TransformListener`` keep the tree; a lookup past its newest
transform by no more than ``ground.tf_tolerance`` takes the newest one (tf2 does not extrapolate). Without it (a
PyPI venv) the node subscribes ``/tf`` (volatile, best effort: matches reliable and best-effort broadcasters) and
``/tf_static`` (transient local, reliable, as tf2's static broadcaster latches it) itself, while active, and fills a
:class:`~cnn_fct_tracker.core.transforms.TransformBuffer` (interpolating at the stamp, extrapolating at most
``ground.tf_tolerance``). Either way :meth:`TfInput.lookup` returns a (4, 4) ``target_T_source`` or None, and a
:class:`~cnn_fct_tracker.core.transforms.LookupWatch` remembers which lookups keep failing, for ``/diagnostics``.
"""

from __future__ import annotations

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from .. import ros_conversions as conv
from ..core.transforms import LookupWatch, Transform, TransformBuffer, TransformError

try:
    import tf2_ros
except ImportError:  # no tf2_ros on PyPI: the node reads /tf itself
    tf2_ros = None


def tf_qos(static: bool) -> QoSProfile:
    """Return the QoS of the ``/tf_static`` (transient local, reliable) or ``/tf`` (volatile, best effort) input."""
    return QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if static else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if static else DurabilityPolicy.VOLATILE)


def transform_of(msg) -> Transform:
    """Return a ``geometry_msgs/Transform`` as the core's :class:`Transform` (ValueError for non-finite numbers)."""
    t, q = msg.translation, msg.rotation
    return Transform((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))


class TfInput:
    """The node's view of the tf tree; see the module docstring.

    Parameters
    ----------
    node : rclpy Node
    tolerance_seconds : float
        How far a lookup may reach past the newest transform.
    timeout_seconds : float
        How long a watched lookup may fail before :meth:`problems` names it.
    use_tf2_ros : bool
        Use tf2_ros if importable (False: always the node's own subscriptions, as tests want).
    """

    def __init__(self, node, tolerance_seconds: float, timeout_seconds: float, use_tf2_ros: bool = True) -> None:
        self.node = node
        self.tolerance_ns = int(tolerance_seconds * 1e9)
        self.watch = LookupWatch(timeout_seconds)
        self.seen: set[str] = set()
        self.listener = None
        if use_tf2_ros and tf2_ros is not None:
            self.buffer = tf2_ros.Buffer()
            self.listener = tf2_ros.TransformListener(self.buffer, node, spin_thread=False)
        else:
            self.buffer = TransformBuffer(max_extrapolation_seconds=tolerance_seconds)
        self.refused = 0  # transforms on /tf that could not be stored (non-finite, a frame to itself)

    def subscribe(self) -> list:
        """Subscribe ``/tf`` and ``/tf_static`` unless tf2_ros listens already; return the subscriptions."""
        if self.listener is not None:
            return []
        return [self.node.create_subscription(TFMessage, topic, lambda msg, s=s: self._on_tf(msg, s), tf_qos(s))
                for topic, s in (("/tf", False), ("/tf_static", True))]

    def _on_tf(self, msg, static: bool) -> None:
        for stamped in msg.transforms:
            try:
                self.buffer.set_transform(stamped.header.frame_id, stamped.child_frame_id,
                                          conv.stamp_to_ns(stamped.header.stamp), transform_of(stamped.transform),
                                          static)
            except ValueError as error:
                self.refused += 1
                self.node.get_logger().warning(f"transform {stamped.header.frame_id!r} <- "
                                               f"{stamped.child_frame_id!r} refused: {error}",
                                               throttle_duration_sec=5.0)

    def _lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        if self.listener is None:
            return self.buffer.lookup(target, source, stamp_ns).matrix()
        from rclpy.time import Time

        try:
            stamped = self.buffer.lookup_transform(target, source, Time(nanoseconds=stamp_ns))
        except tf2_ros.ExtrapolationException as error:  # the newest one, if close enough
            try:
                stamped = self.buffer.lookup_transform(target, source, Time())
            except tf2_ros.TransformException:
                raise TransformError(str(error)) from None
            if abs(conv.stamp_to_ns(stamped.header.stamp) - stamp_ns) > self.tolerance_ns:
                raise TransformError(str(error)) from None
        except tf2_ros.TransformException as error:
            raise TransformError(f"no transform {target} <- {source}: {error}") from None
        return transform_of(stamped.transform).matrix()

    def lookup(self, target: str, source: str, stamp_ns: int, watched: bool = True) -> np.ndarray | None:
        """Return ``target_T_source`` (4, 4) at ``stamp_ns``, or None when tf cannot say.

        ``watched``: a failure counts towards :meth:`problems` (False: only once this lookup has worked before,
        for a transform that has a fallback, such as the camera's mounting).
        """
        key = f"{target} <- {source}"
        try:
            matrix = self._lookup(target, source, stamp_ns)
        except TransformError as error:
            if watched or key in self.seen:
                self.watch.failed(key, str(error))
            return None
        self.seen.add(key)
        self.watch.succeeded(key)
        return matrix

    def peek(self, target: str, source: str, stamp_ns: int) -> np.ndarray | None:
        """Return :meth:`lookup`'s answer without counting a failure anywhere (an optional extra lookup)."""
        try:
            return self._lookup(target, source, stamp_ns)
        except TransformError:
            return None

    def problems(self) -> list[str]:
        """Return the lookups failing for longer than the timeout, one line each naming the frames."""
        return self.watch.problems()
