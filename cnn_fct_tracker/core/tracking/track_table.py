# SPDX-License-Identifier: Apache-2.0
"""Track state as a table: one row per track, one array per field (a struct of arrays).

The tracker's phases (predict, associate, update, prune, spawn) work on whole columns at once;
stages add columns of their own (the CNN feature, the colour histogram, the FCT model) with
:meth:`TrackTable.add_column`. Rows keep their order of birth, so "the oldest track" is a row index.
"""

from __future__ import annotations

import enum
from typing import Any

import numpy as np

from ..boxes import xyah_to_tlwh
from ..detections import TrackKinematics, TrackOutputs, TrackStatus
from .kalman import KalmanFilter


class TrackState(enum.IntEnum):
    """Lifecycle state of a track."""

    TENTATIVE = 0
    CONFIRMED = 1
    LOST = 2
    REMOVED = 3


class IdCounter:
    """Hands out track IDs; inject one to share an ID space or to restart numbering."""

    def __init__(self, start: int = 1) -> None:
        if start < 0:
            raise ValueError(f"IdCounter start must be >= 0, got {start}")
        self._start = start
        self._next = start

    def __call__(self) -> int:
        value = self._next
        self._next += 1
        return value

    def reset(self) -> None:
        """Start again from the first ID."""
        self._next = self._start


# Plain ints for comparisons on the hot path (an IntEnum member lookup is a Python call each time).
TENTATIVE, CONFIRMED, LOST, REMOVED = (int(s) for s in TrackState)

#: The core columns: name -> (shape of one row, dtype, fill value of a new row).
CORE_COLUMNS: dict[str, tuple[tuple[int, ...], Any, Any]] = {
    "track_id": ((), np.int64, 0),
    "state": ((), np.int8, int(TrackState.TENTATIVE)),
    "mean": ((8,), np.float64, 0.0),
    "covariance": ((8, 8), np.float64, 0.0),
    "hits": ((), np.int64, 1),
    "time_since_update": ((), np.float64, 0.0),
    "age": ((), np.float64, 0.0),  # frames since birth
    "score": ((), np.float64, 0.0),
    "class_id": ((), np.int64, 0),
    "detection_box": ((4,), np.float64, np.nan),  # NaN: never matched (a newborn)
    "held_box": ((4,), np.float64, np.nan),  # NaN: not held by appearance this frame
}


class TrackTable:
    """Columns of equal length, one row per track.

    Array columns are numpy arrays of shape ``(N,) + row_shape``; object columns (for per-track
    models that are objects, such as FCT) are lists of length ``N``.
    """

    def __init__(self) -> None:
        self._specs: dict[str, tuple[tuple[int, ...], Any, Any]] = {}
        self.objects: dict[str, list] = {}
        for name, (shape, dtype, fill) in CORE_COLUMNS.items():
            self.add_column(name, shape, dtype, fill)

    # Array columns are plain attributes (``table.mean``), so reading one costs no call on the hot path;
    # replacing one (``table.mean = new``) must keep its length and row shape.

    def __len__(self) -> int:
        return len(self.track_id)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """Every array column, by name."""
        return {name: self.__dict__[name] for name in self._specs}

    def has(self, name: str) -> bool:
        """Say whether a column of that name exists."""
        return name in self._specs or name in self.objects

    def add_column(self, name: str, row_shape: tuple[int, ...] = (), dtype: Any = np.float64,
                   fill: Any = 0.0) -> None:
        """Add an array column (existing rows get ``fill``); a column that exists is left as it is."""
        if self.has(name):
            return
        if hasattr(self, name):
            raise ValueError(f"TrackTable.add_column: {name!r} is a method or attribute, not a column name")
        rows = len(self) if "track_id" in self._specs else 0
        self._specs[name] = (tuple(row_shape), dtype, fill)
        setattr(self, name, np.full((rows,) + tuple(row_shape), fill, dtype=dtype))

    def add_object_column(self, name: str) -> None:
        """Add a column of Python objects (existing rows get None)."""
        if not self.has(name):
            self.objects[name] = [None] * len(self)

    def set(self, name: str, values: np.ndarray) -> None:
        """Replace a whole array column (same length and row shape)."""
        values = np.asarray(values, dtype=self._specs[name][1])
        current = self.__dict__[name]
        if values.shape != current.shape:
            raise ValueError(f"TrackTable.set({name!r}): shape {values.shape}, expected {current.shape}")
        self.__dict__[name] = values

    def append(self, count: int, **values: Any) -> np.ndarray:
        """Add ``count`` rows; columns not given get their fill value. Returns the new rows' indices."""
        start = len(self)
        unknown = set(values) - set(self._specs) - set(self.objects)
        if unknown:
            raise KeyError(f"TrackTable.append: unknown columns {sorted(unknown)}")
        for name, (shape, dtype, fill) in self._specs.items():
            if name in values:
                block = np.asarray(values[name], dtype=dtype).reshape((count,) + shape)
            else:
                block = np.full((count,) + shape, fill, dtype=dtype)
            self.__dict__[name] = np.concatenate([self.__dict__[name], block])
        for name, column in self.objects.items():
            column.extend(values.get(name, [None] * count))
        return np.arange(start, start + count)

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the rows where ``mask`` (N,) is true, in their order."""
        mask = np.asarray(mask, dtype=bool)
        if mask.all():
            return
        for name in self._specs:
            self.__dict__[name] = self.__dict__[name][mask]
        for name, column in self.objects.items():
            self.objects[name] = [item for item, kept in zip(column, mask) if kept]

    def clear(self) -> None:
        """Remove every row (the columns stay)."""
        self.keep(np.zeros(len(self), dtype=bool))

    def boxes_tlwh(self, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Return the (K, 4) Kalman box estimates of ``rows``."""
        return xyah_to_tlwh(self.mean[rows, :4])

    def in_state(self, *states: TrackState) -> np.ndarray:
        """Return the (N,) bool mask of the rows in any of ``states``."""
        mask = self.state == int(states[0])
        for other in states[1:]:
            mask |= self.state == int(other)
        return mask

    def predict(self, kalman: KalmanFilter, dt: float) -> None:
        """Every row's Kalman state moved ``dt`` frames ahead.

        Held boxes belong to the frame they were found in, so they are cleared.
        """
        mean = self.mean.copy()
        mean[self.state != CONFIRMED, 7] = 0.0  # a lost track's height velocity is unreliable
        self.mean, self.covariance = kalman.predict(mean, self.covariance, dt)
        self.time_since_update = self.time_since_update + dt
        self.age = self.age + dt
        self.held_box[:] = np.nan

    def assimilate(self, rows: np.ndarray, boxes_tlwh: np.ndarray, scores: np.ndarray, class_ids: np.ndarray,
                   min_hits: int) -> np.ndarray:
        """Lifecycle counters of rows matched to detections (the Kalman state is updated apart).

        A lost row is confirmed again; a tentative one after ``min_hits`` matches. Returns the (K,)
        mask of the rows that were lost.
        """
        revived = self.state[rows] == LOST
        self.detection_box[rows] = boxes_tlwh
        self.score[rows] = scores
        self.class_id[rows] = class_ids
        self.time_since_update[rows] = 0.0
        self.hits[rows] += 1
        confirm = revived | ((self.state[rows] == TENTATIVE) & (self.hits[rows] >= min_hits))
        self.state[rows[confirm]] = CONFIRMED
        return revived

    def drop_excess(self, max_rows: int) -> None:
        """Keep at most ``max_rows`` rows: the lost ones unseen longest go first, then the fewest hits."""
        excess = len(self) - max_rows
        if excess <= 0:
            return
        lost = (self.state == LOST).nonzero()[0]
        drop = lost[np.argsort(-self.time_since_update[lost], kind="stable")][:excess]
        if len(drop) < excess:
            rest = np.setdiff1d(np.arange(len(self)), drop)
            drop = np.concatenate([drop, rest[np.argsort(self.hits[rest], kind="stable")][:excess - len(drop)]])
        keep = np.ones(len(self), dtype=bool)
        keep[drop] = False
        self.keep(keep)

    def _reported(self, report_detection_box: bool) -> tuple[np.ndarray, np.ndarray]:
        """Return the (N,) mask of rows reported this frame and the (N, 4) boxes a reported row shows."""
        held = np.isfinite(self.held_box[:, 0])
        shown = (self.state == CONFIRMED) & ((self.time_since_update == 0) | held)
        boxes = self.boxes_tlwh()
        if report_detection_box:
            boxes = np.where(np.isfinite(self.detection_box[:, :1]) & shown[:, None], self.detection_box, boxes)
        return shown, np.where(held[:, None], self.held_box, boxes)

    def outputs(self, report_detection_box: bool) -> TrackOutputs:
        """Report the confirmed rows matched or held in this frame.

        Their box is the held box, else the matched detection's (``report_detection_box``), else
        the Kalman estimate.
        """
        shown, boxes = self._reported(report_detection_box)
        return TrackOutputs(self.track_id[shown].copy(), boxes[shown], self.score[shown].copy(),
                            self.class_id[shown].copy())

    def kinematics(self, report_detection_box: bool, frame_rate: float) -> TrackKinematics:
        """Every kept row's state in pixels and seconds (:class:`TrackKinematics`) at ``frame_rate`` frames/s."""
        keep = self.state != REMOVED
        shown, boxes = self._reported(report_detection_box)
        status = np.full(len(self), int(TrackStatus.LOST), dtype=np.int64)
        status[self.state == TENTATIVE] = TrackStatus.TENTATIVE
        confirmed = self.state == CONFIRMED
        status[confirmed & (self.time_since_update == 0)] = TrackStatus.CONFIRMED
        status[confirmed & (self.time_since_update > 0)] = TrackStatus.COASTING
        per_second = np.r_[np.ones(4), np.full(4, frame_rate)]
        return TrackKinematics(
            self.track_id[keep].copy(), status[keep], self.class_id[keep].copy(), self.score[keep].copy(),
            boxes[keep], shown[keep], self.age[keep] / frame_rate, self.time_since_update[keep] / frame_rate,
            self.hits[keep].copy(), self.mean[keep] * per_second,
            self.covariance[keep] * per_second[:, None] * per_second[None, :])
