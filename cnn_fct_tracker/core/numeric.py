# SPDX-License-Identifier: Apache-2.0
"""Small numeric helpers shared by the core."""

from __future__ import annotations

import numpy as np


def logistic(x: np.ndarray | float) -> np.ndarray:
    """1 / (1 + exp(-x)), with ``x`` clipped to [-50, 50] so that it never overflows."""
    return 1.0 / (1.0 + np.exp(-np.clip(x, -50.0, 50.0)))


#: Frame rate assumed when the input does not say (a typical camera).
DEFAULT_FRAME_RATE = 30.0


def seconds_to_frames(seconds: float, frame_rate: float) -> int:
    """Return ``seconds`` as the nearest whole number of frames at ``frame_rate`` (1e-9 absorbs float error)."""
    return int(np.floor(seconds * frame_rate + 0.5 + 1e-9))


def check_frame_rate(frame_rate: float, owner: str = "frame_rate") -> float:
    """Return ``frame_rate`` as a float; ValueError naming ``owner`` unless it lies in (0, 1000]."""
    try:
        value = float(frame_rate)
    except (TypeError, ValueError):
        raise ValueError(f"{owner} must be a number of frames per second, got {frame_rate!r}") from None
    if not (np.isfinite(value) and 0 < value <= 1000):
        raise ValueError(f"{owner} must lie in (0, 1000] frames per second, got {frame_rate!r}")
    return value
