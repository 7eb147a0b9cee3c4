# SPDX-License-Identifier: Apache-2.0
"""Small numeric helpers shared by the core."""

from __future__ import annotations

import numpy as np


def logistic(x: np.ndarray | float) -> np.ndarray:
    """1 / (1 + exp(-x)), with ``x`` clipped to [-50, 50] so that it never overflows."""
    return 1.0 / (1.0 + np.exp(-np.clip(x, -50.0, 50.0)))
