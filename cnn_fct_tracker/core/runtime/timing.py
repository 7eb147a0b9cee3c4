# SPDX-License-Identifier: Apache-2.0
"""Frame timing from message stamps, and pairing of detections with the image they came from.

ROS-free: both work on integer nanosecond stamps, so they are tested without a ROS graph.
"""

from __future__ import annotations

import enum
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import Any

import numpy as np


class StampEvent(enum.Enum):
    """How a stamp relates to the previous one."""

    FIRST = "first"
    NEXT = "next"
    GAP = "gap"              # frames were dropped: coast by the whole gap
    DUPLICATE = "duplicate"  # same stamp again
    STALE = "stale"          # slightly older than the last one (out of order): not processed
    BACKWARD = "backward"    # time went back far (a looping bag): reset


class FrameClock:
    """Turns stamps into elapsed frames.

    Parameters
    ----------
    frame_rate : float
        Frames per second; 0 infers the period from the median of recent stamp differences.
    gap_factor : float
        A difference above ``gap_factor`` periods is reported as :attr:`StampEvent.GAP`.
    reset_jump : float
        A step back in time of more than this many seconds is :attr:`StampEvent.BACKWARD` (reset);
        a smaller one is :attr:`StampEvent.STALE` (an out-of-order message).
    """

    def __init__(self, frame_rate: float = 0.0, gap_factor: float = 1.5, reset_jump: float = 1.0) -> None:
        if frame_rate < 0 or not np.isfinite(frame_rate):
            raise ValueError(f"FrameClock: frame_rate must be >= 0 (0 = infer), got {frame_rate}")
        if not reset_jump >= 0:
            raise ValueError(f"FrameClock: reset_jump must be >= 0 seconds, got {reset_jump}")
        self.frame_rate = frame_rate
        self.gap_factor = gap_factor
        self.reset_jump_ns = int(reset_jump * 1e9)
        self.reset()

    def reset(self) -> None:
        self.last_ns: int | None = None
        self._deltas: deque[int] = deque(maxlen=15)

    @property
    def period_ns(self) -> float | None:
        """Frame period in nanoseconds (given, or inferred; None before two stamps)."""
        if self.frame_rate > 0:
            return 1e9 / self.frame_rate
        if not self._deltas:
            return None
        return float(np.median(self._deltas))

    def step(self, stamp_ns: int) -> tuple[float, StampEvent]:
        """Advance to ``stamp_ns``; returns ``(dt_frames, event)``.

        ``dt`` is 1 for the first stamp, a duplicate, a stale stamp and a backward jump; otherwise the elapsed
        time in periods, rounded to 1e-3 so that jitter of a nanosecond changes nothing.
        """
        last = self.last_ns
        if last is None:
            self.last_ns = stamp_ns
            return 1.0, StampEvent.FIRST
        if stamp_ns == last:
            return 1.0, StampEvent.DUPLICATE
        if stamp_ns < last and last - stamp_ns <= self.reset_jump_ns:
            return 1.0, StampEvent.STALE  # the clock stays where it was
        if stamp_ns < last:
            self.reset()
            self.last_ns = stamp_ns
            return 1.0, StampEvent.BACKWARD
        delta = stamp_ns - last
        self.last_ns = stamp_ns
        period = self.period_ns
        if self.frame_rate <= 0:
            # Infer from the smallest recent differences too, so a dropped frame never becomes "the period".
            self._deltas.append(delta)
            period = float(np.median(self._deltas)) if period is None else min(period, float(np.median(self._deltas)))
        dt = max(1e-3, round(delta / period, 3))
        return dt, (StampEvent.GAP if dt > self.gap_factor else StampEvent.NEXT)


@dataclass(frozen=True)
class Paired:
    """Detections ready for the tracker, with their image if it arrived (else ``None``)."""

    stamp_ns: int
    detections: Any
    image: Any | None


class StampPairer:
    """Pairs detections with the image of exactly the same stamp, with bounded caches.

    Both streams are assumed to arrive in stamp order (each on its own). Detections whose image
    cannot come any more (a newer image arrived, or the pending queue is full) are released
    without an image, so every detections message produces exactly one output. A stamp that
    arrives twice (a driver re-sending a frame) is one frame: every detections message of it is
    released with its image, however the four messages interleave, and none waits for a later frame.

    Parameters
    ----------
    max_images : int
        Images kept waiting for their detections.
    max_pending : int
        Detections kept waiting for their image (messages, counting repeats of a stamp).
    """

    def __init__(self, max_images: int = 30, max_pending: int = 30) -> None:
        if max_images < 1 or max_pending < 1:
            raise ValueError("StampPairer: max_images and max_pending must be >= 1")
        self.max_images = max_images
        self.max_pending = max_pending
        self.reset()

    def reset(self) -> None:
        """Forget every cached image and release nothing (the caller starts a new timeline)."""
        self._images: OrderedDict[int, Any] = OrderedDict()
        self._pending: OrderedDict[int, list[Any]] = OrderedDict()
        self._pending_count = 0
        self._newest_image_ns: int | None = None
        self._last_paired: tuple[int, Any] | None = None  # the newest stamp paired, with its image
        self.evicted_images = 0

    def add_image(self, stamp_ns: int, image: Any) -> list[Paired]:
        """Register an image; returns detections that are now ready, oldest first."""
        if self._newest_image_ns is not None and stamp_ns < self._newest_image_ns:
            self._images.clear()  # time went back: what is cached belongs to the old timeline
            self._last_paired = None
        self._newest_image_ns = stamp_ns
        ready = []
        for pending_stamp in list(self._pending):
            if pending_stamp < stamp_ns:
                ready += self._release(pending_stamp, self._images.pop(pending_stamp, None))
            elif pending_stamp == stamp_ns:
                ready += self._release(pending_stamp, image)
                return ready
        self._images[stamp_ns] = image
        while len(self._images) > self.max_images:
            self._images.popitem(last=False)
            self.evicted_images += 1
        return ready

    def add_detections(self, stamp_ns: int, detections: Any) -> list[Paired]:
        """Register detections; returns what is now ready, oldest first."""
        if stamp_ns in self._images:
            image = self._images.pop(stamp_ns)
            self._last_paired = (stamp_ns, image)
            return self._flush_before(stamp_ns) + [Paired(stamp_ns, detections, image)]
        if self._last_paired is not None and self._last_paired[0] == stamp_ns:
            # The same frame again after its image was used: it will not come a second time.
            return self._flush_before(stamp_ns) + [Paired(stamp_ns, detections, self._last_paired[1])]
        if self._newest_image_ns is not None and stamp_ns < self._newest_image_ns:
            return self._flush_before(stamp_ns) + [Paired(stamp_ns, detections, None)]  # its image was lost
        self._pending.setdefault(stamp_ns, []).append(detections)
        self._pending_count += 1
        ready = []
        while self._pending_count > self.max_pending:
            ready += self._release(next(iter(self._pending)), None)
        return ready

    def _release(self, stamp_ns: int, image: Any) -> list[Paired]:
        waiting = self._pending.pop(stamp_ns)
        self._pending_count -= len(waiting)
        if image is not None:
            self._last_paired = (stamp_ns, image)
        return [Paired(stamp_ns, detections, image) for detections in waiting]

    def _flush_before(self, stamp_ns: int) -> list[Paired]:
        ready = []
        for pending_stamp in list(self._pending):
            if pending_stamp < stamp_ns:
                ready += self._release(pending_stamp, None)
        return ready

    @property
    def pending_count(self) -> int:
        """Detections messages waiting for their image."""
        return self._pending_count

    def release_pending(self) -> list[Paired]:
        """Release every detections message still waiting, without its image, oldest first."""
        ready = []
        for pending_stamp in list(self._pending):
            ready += self._release(pending_stamp, None)
        return ready


class ImageWatchdog:
    """Whether detections should still wait for their image: not once one has waited ``timeout`` seconds in vain.

    An external detector, or a wrong remap of ``image``, means no image comes; pairing would then hold
    every detections message until the cache overflows. The clock starts when detections begin to wait
    (not at start-up: a bag may take a while to start playing) and stops at the next image. Times are
    the caller's monotonic clock.

    Parameters
    ----------
    timeout : float
        Seconds a detections message waits without any image arriving before detections are tracked
        alone (until an image comes); 0 waits for ever.
    """

    def __init__(self, timeout: float) -> None:
        if not (timeout >= 0.0 and np.isfinite(timeout)):
            raise ValueError(f"ImageWatchdog: timeout must be a finite number of seconds >= 0, got {timeout!r}")
        self.timeout = float(timeout)
        self._waiting_since: float | None = None
        self.waiting = True  # False: detections-only operation

    def detections_arrived(self, now: float) -> None:
        """Note detections that wait for their image."""
        if self._waiting_since is None:
            self._waiting_since = now

    def image_arrived(self) -> bool:
        """Note an image; True when this ends a detections-only spell."""
        self._waiting_since = None
        resumed = not self.waiting
        self.waiting = True
        return resumed

    def check(self, now: float) -> bool:
        """Say whether the images have just timed out (detections go on alone from now)."""
        if self.waiting and self.timeout > 0 and self._waiting_since is not None \
                and now - self._waiting_since > self.timeout:
            self.waiting, self._waiting_since = False, None
            return True
        return False


class ImagePairing:
    """Detections paired with their image by stamp, never waiting for images that do not come.

    A :class:`StampPairer` while images arrive; after ``timeout`` seconds of a detections message
    waiting in vain (:class:`ImageWatchdog`), what waits is released without an image and
    detections pass straight through until an image comes again. Without ``use_image`` every
    detections message passes straight through.
    """

    def __init__(self, use_image: bool, cache_size: int, timeout: float) -> None:
        self.use_image = use_image
        self.pairer = StampPairer(cache_size, cache_size)
        self.watchdog = ImageWatchdog(timeout if use_image else 0.0)

    def add_image(self, stamp_ns: int, image: Any) -> tuple[list[Paired], bool]:
        """Register an image: what is now ready, and whether this ends a detections-only spell."""
        resumed = self.watchdog.image_arrived()
        return self.pairer.add_image(stamp_ns, image), resumed

    def add_detections(self, stamp_ns: int, detections: Any, now: float) -> list[Paired]:
        """Register detections (``now``: the caller's monotonic clock); returns what is ready, oldest first."""
        if not (self.use_image and self.watchdog.waiting):
            return [Paired(stamp_ns, detections, None)]
        ready = self.pairer.add_detections(stamp_ns, detections)
        if self.pairer.pending_count:
            self.watchdog.detections_arrived(now)
        return ready

    def check(self, now: float) -> list[Paired] | None:
        """None, or (when images just timed out) every detections message that waited, released without image."""
        return self.pairer.release_pending() if self.watchdog.check(now) else None
