# SPDX-License-Identifier: Apache-2.0
"""Rigid transforms between named frames over time, kept and looked up as tf2 does, without ROS.

:class:`TransformBuffer` holds, per child frame, its parent and either one static transform or a short history
of stamped ones (what ``/tf_static`` and ``/tf`` carry: the pose of ``child`` in ``parent``, ``parent_T_child``).
:meth:`TransformBuffer.lookup` walks the tree between any two frames through their common ancestor and evaluates
every dynamic edge at the stamp asked: translation interpolated linearly, rotation by slerp between the samples
either side; past the newest sample (or before the oldest) it extrapolates at the last two samples' rate, but at
most ``max_extrapolation_seconds`` (tf2 itself never extrapolates; a small bound absorbs an odometry message that
is a few milliseconds behind the camera). Whatever cannot be looked up raises :class:`TransformError` naming the
frames and why (unknown frame, not connected, too far from the data).

Conventions are tf2's: quaternions ``(x, y, z, w)``, ``lookup(target, source)`` returns ``target_T_source``, the
transform that maps a point given in ``source`` into ``target`` (``p_target = R p_source + t``).

:class:`LookupWatch` says which lookups have been failing for longer than a bound (for a diagnostic).
"""

from __future__ import annotations

import bisect
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

NS_PER_S = 1_000_000_000


class TransformError(LookupError):
    """A transform cannot be looked up (or stored); the message names the frames."""


def _unit_quaternion(q: object, owner: str) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(q)) if q.size == 4 and np.all(np.isfinite(q)) else 0.0
    if norm < 1e-9:
        raise ValueError(f"{owner}: rotation must be 4 finite numbers (x, y, z, w) of non-zero norm, got {q.tolist()}")
    return q / norm


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Return the (3, 3) rotation of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Return the unit quaternion ``(x, y, z, w)``, w >= 0, of a (3, 3) rotation (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q) * (1.0 if q[3] >= 0 else -1.0)


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the Hamilton product ``a b`` of two quaternions ``(x, y, z, w)`` (rotate by b, then by a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (0) to ``q1`` (1) along the shorter arc; outside [0, 1] extrapolates.

    Nearly equal quaternions are interpolated linearly and renormalised (the arc is then a straight line).
    """
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # q and -q are the same rotation: take the short way
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + fraction * (q1 - q0)
        return q / np.linalg.norm(q)
    angle = np.arccos(min(dot, 1.0))
    return (np.sin((1.0 - fraction) * angle) * q0 + np.sin(fraction * angle) * q1) / np.sin(angle)


@dataclass(frozen=True, eq=False)
class Transform:
    """A rigid transform ``parent_T_child``: ``translation`` (3,) metres, ``rotation`` (4,) unit quaternion xyzw.

    Built from any sequences; the rotation is normalised and ValueError names a malformed field.
    """

    translation: np.ndarray = (0.0, 0.0, 0.0)
    rotation: np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.size != 3 or not np.all(np.isfinite(t)):
            raise ValueError(f"Transform.translation must be 3 finite numbers, got {t.tolist()}")
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "rotation", _unit_quaternion(self.rotation, "Transform.rotation"))

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> "Transform":
        """Build from a (4, 4) homogeneous matrix (its rotation block must be a rotation)."""
        m = np.asarray(matrix, dtype=np.float64)
        return cls(m[:3, 3], matrix_to_quaternion(m[:3, :3]))

    def matrix(self) -> np.ndarray:
        """Return the (4, 4) homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = quaternion_to_matrix(self.rotation)
        m[:3, 3] = self.translation
        return m

    def inverse(self) -> "Transform":
        """Return ``child_T_parent``."""
        conjugate = self.rotation * np.array([-1.0, -1.0, -1.0, 1.0])
        return Transform(-(quaternion_to_matrix(conjugate) @ self.translation), conjugate)

    def __matmul__(self, other: "Transform") -> "Transform":
        """``a_T_b @ b_T_c`` is ``a_T_c``."""
        return Transform(quaternion_to_matrix(self.rotation) @ other.translation + self.translation,
                         quaternion_multiply(self.rotation, other.rotation))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 3) points given in the child frame into the parent frame."""
        return np.asarray(points, dtype=np.float64) @ quaternion_to_matrix(self.rotation).T + self.translation


def interpolate(a: Transform, b: Transform, fraction: float) -> Transform:
    """Transform at ``fraction`` from ``a`` (0) to ``b`` (1): translation linear, rotation slerp; may extrapolate."""
    return Transform(a.translation + fraction * (b.translation - a.translation), slerp(a.rotation, b.rotation,
                                                                                         fraction))


def _seconds(stamp_ns: int) -> str:
    return f"{stamp_ns / NS_PER_S:.3f} s"


def _frame(name: object) -> str:
    """Return a tf frame id as tf2 keys it (no leading slash); ValueError when empty or not text."""
    if not isinstance(name, str) or not name.strip("/") or any(c.isspace() for c in name):
        raise ValueError(f"a frame id must be a non-empty name without spaces, got {name!r}")
    return name.lstrip("/")


class _Edge:
    """One child's link to its parent: a static transform, or a sorted history of stamped ones."""

    def __init__(self, parent: str, static: bool) -> None:
        self.parent, self.static = parent, static
        self.stamps: list[int] = []
        self.transforms: list[Transform] = []

    def add(self, stamp_ns: int, transform: Transform, cache_ns: int, max_samples: int) -> None:
        if self.static:
            self.stamps, self.transforms = [stamp_ns], [transform]
            return
        if self.stamps and stamp_ns < self.stamps[-1] - cache_ns:
            self.stamps, self.transforms = [], []  # time jumped back (a bag started again): old history is void
        index = bisect.bisect_left(self.stamps, stamp_ns)
        if index < len(self.stamps) and self.stamps[index] == stamp_ns:
            self.transforms[index] = transform  # the same stamp again: the newer message wins
        else:
            self.stamps.insert(index, stamp_ns)
            self.transforms.insert(index, transform)
        keep = bisect.bisect_left(self.stamps, self.stamps[-1] - cache_ns)
        keep = max(keep, len(self.stamps) - max_samples)
        if keep > 0:
            del self.stamps[:keep], self.transforms[:keep]

    def at(self, child: str, stamp_ns: int, max_extrapolation_ns: int) -> Transform:
        """``parent_T_child`` at ``stamp_ns``; TransformError naming the edge when too far from its data."""
        if self.static:
            return self.transforms[0]
        stamps, transforms = self.stamps, self.transforms
        index = bisect.bisect_left(stamps, stamp_ns)
        if index < len(stamps) and stamps[index] == stamp_ns:
            return transforms[index]
        if 0 < index < len(stamps):
            before, after = stamps[index - 1], stamps[index]
            return interpolate(transforms[index - 1], transforms[index], (stamp_ns - before) / (after - before))
        future = index == len(stamps)
        gap = stamp_ns - stamps[-1] if future else stamps[0] - stamp_ns
        if gap > max_extrapolation_ns:
            side = (f"past the newest ({_seconds(stamps[-1])})" if future
                    else f"before the oldest ({_seconds(stamps[0])})")
            raise TransformError(f"{self.parent} <- {child} at {_seconds(stamp_ns)} would extrapolate "
                                 f"{gap / NS_PER_S:.3f} s {side}; the bound is {max_extrapolation_ns / NS_PER_S:g} s")
        if len(stamps) == 1:
            return transforms[0]
        i, j = (len(stamps) - 2, len(stamps) - 1) if future else (0, 1)
        return interpolate(transforms[i], transforms[j], (stamp_ns - stamps[i]) / (stamps[j] - stamps[i]))


class TransformBuffer:
    """The transform tree over time; see the module docstring.

    Parameters
    ----------
    cache_seconds : float
        History kept per dynamic edge, back from its newest sample (tf2's default is 10 s).
    max_extrapolation_seconds : float
        How far past the newest (or before the oldest) sample of a dynamic edge a lookup may go; 0: never.
    max_samples : int
        History bound per edge whatever the stamps (bounded memory against a flood of stamps).

    Safe to fill from one thread (a ``/tf`` callback) while another looks up (a ``drop_when_busy`` worker).
    """

    def __init__(self, cache_seconds: float = 10.0, max_extrapolation_seconds: float = 0.0,
                 max_samples: int = 10_000) -> None:
        if not (cache_seconds > 0 and max_extrapolation_seconds >= 0 and max_samples >= 2):
            raise ValueError("TransformBuffer: cache_seconds must be > 0, max_extrapolation_seconds >= 0 and "
                             f"max_samples >= 2, got {cache_seconds}, {max_extrapolation_seconds}, {max_samples}")
        self.cache_ns = int(cache_seconds * NS_PER_S)
        self.max_extrapolation_ns = int(max_extrapolation_seconds * NS_PER_S)
        self.max_samples = int(max_samples)
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()

    def set_transform(self, parent: str, child: str, stamp_ns: int, transform: Transform,
                      static: bool = False) -> None:
        """Store ``parent_T_child`` at ``stamp_ns`` (static: for all time).

        A child given a new parent, or switching between static and dynamic, starts afresh (tf2 keeps one parent
        per frame). Raises ValueError naming the frames for an empty or equal pair.
        """
        parent, child = _frame(parent), _frame(child)
        if parent == child:
            raise ValueError(f"a transform from frame {child!r} to itself cannot be stored")
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                edge = self._edges[child] = _Edge(parent, static)
            edge.add(int(stamp_ns), transform, self.cache_ns, self.max_samples)

    def frames(self) -> set[str]:
        """Every frame named so far, as parent or child."""
        with self._lock:
            return self._frames()

    def _frames(self) -> set[str]:
        return set(self._edges) | {edge.parent for edge in self._edges.values()}

    def clear(self) -> None:
        """Forget every transform."""
        with self._lock:
            self._edges.clear()

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to its root."""
        chain, seen = [frame], {frame}
        while chain[-1] in self._edges:
            parent = self._edges[chain[-1]].parent
            if parent in seen:
                raise TransformError(f"the transforms above {frame} form a loop through {parent}")
            chain.append(parent)
            seen.add(parent)
        return chain

    def _up(self, chain: list[str], stamp_ns: int) -> Transform:
        """``chain[-1]_T_chain[0]`` at ``stamp_ns``."""
        result = Transform()
        for child in chain[:-1]:
            result = self._edges[child].at(child, stamp_ns, self.max_extrapolation_ns) @ result
        return result

    def lookup(self, target: str, source: str, stamp_ns: int | None = None) -> Transform:
        """Return ``target_T_source`` at ``stamp_ns`` (None: the newest stamp every dynamic edge on the way has).

        Raises
        ------
        TransformError
            A frame is unknown, the two are not connected, or an edge has no data close enough to the stamp; the
            message names ``target <- source`` and the edge at fault.
        """
        target, source = _frame(target), _frame(source)
        if target == source:
            return Transform()
        with self._lock:
            return self._lookup(target, source, stamp_ns)

    def _lookup(self, target: str, source: str, stamp_ns: int | None) -> Transform:
        known = self._frames()
        for frame in (target, source):
            if frame not in known:
                listed = ", ".join(sorted(known)[:12]) or "none yet"
                raise TransformError(f"no transform {target} <- {source}: frame {frame} is unknown "
                                     f"(frames known: {listed})")
        up_source, up_target = self._chain(source), self._chain(target)
        ancestors = set(up_target)
        common = next((frame for frame in up_source if frame in ancestors), None)
        if common is None:
            raise TransformError(f"no transform {target} <- {source}: they are not connected ({source}'s tree has "
                                 f"root {up_source[-1]}, {target}'s has {up_target[-1]})")
        up_source = up_source[:up_source.index(common) + 1]
        up_target = up_target[:up_target.index(common) + 1]
        if stamp_ns is None:
            newest = [self._edges[c].stamps[-1] for c in up_source[:-1] + up_target[:-1] if not self._edges[c].static]
            stamp_ns = min(newest) if newest else 0
        try:
            return self._up(up_target, stamp_ns).inverse() @ self._up(up_source, stamp_ns)
        except TransformError as error:
            raise TransformError(f"no transform {target} <- {source} at {_seconds(stamp_ns)}: {error}") from None

    def can_transform(self, target: str, source: str, stamp_ns: int | None = None) -> bool:
        """Tell whether :meth:`lookup` would succeed."""
        try:
            self.lookup(target, source, stamp_ns)
        except TransformError:
            return False
        return True


class LookupWatch:
    """Which lookups have failed without a success for longer than ``timeout_seconds`` (for a diagnostic).

    Keyed by whatever the caller names a lookup by (``"odom <- base_link"``). ``clock`` is monotonic seconds.
    """

    def __init__(self, timeout_seconds: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.timeout = float(timeout_seconds)
        self.clock = clock
        self._failing: dict[str, tuple[float, str]] = {}

    def succeeded(self, key: str) -> None:
        """Record that the lookup ``key`` worked: it is no longer failing."""
        self._failing.pop(key, None)

    def failed(self, key: str, reason: str) -> None:
        """Record that the lookup ``key`` failed for ``reason`` (the first failure in a row starts its clock)."""
        since = self._failing.get(key, (self.clock(), ""))[0]
        self._failing[key] = (since, reason)

    def problems(self) -> list[str]:
        """One line per lookup failing for longer than the timeout: how long, and the last reason."""
        now = self.clock()
        lines = []
        for key, (since, reason) in sorted(self._failing.items()):
            if now - since > self.timeout:
                if reason.startswith(f"no transform {key}") and ": " in reason:  # the frames are named already
                    reason = reason.split(": ", 1)[1]
                lines.append(f"no transform {key} for {now - since:.1f} s ({reason})")
        return lines

    def clear(self) -> None:
        """Forget every failure."""
        self._failing.clear()
