# SPDX-License-Identifier: Apache-2.0
"""cnn_fct_tracker: multi-object tracking with the CNN-FCT method, as ROS 2 Jazzy nodes.

The public Python API, without ROS (each name is imported on first use, so ``import cnn_fct_tracker`` stays cheap
for the nodes and the command line)::

    from cnn_fct_tracker import Detections, Tracker, TrackerConfig

    tracker = Tracker(TrackerConfig(), frame_rate=25.0)
    tracks = tracker.update(Detections(boxes_tlwh=[[10, 20, 40, 90]], scores=[0.9], class_ids=[0]), image=frame)

The algorithms live in :mod:`cnn_fct_tracker.core` (wings: ``tracking``, ``detection``, ``appearance``, ``data``,
``runtime``, ``training``); message conversion in :mod:`cnn_fct_tracker.ros_conversions`; the nodes in
:mod:`cnn_fct_tracker.nodes`; the ``cnn-fct`` command line in :mod:`cnn_fct_tracker.cli`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_EXPORTS = {
    "Detections": "cnn_fct_tracker.core.detections",
    "TrackOutputs": "cnn_fct_tracker.core.detections",
    "Tracker": "cnn_fct_tracker.core.tracking.tracker",
    "TrackerConfig": "cnn_fct_tracker.core.tracking.tracker_config",
    "DetectorConfig": "cnn_fct_tracker.core.detection.detectors",
    "create_detector": "cnn_fct_tracker.core.detection.detectors",
    "FrameDetector": "cnn_fct_tracker.core.detection.detection_routing",
    "SegmentationConfig": "cnn_fct_tracker.core.detection.segmentation",
    "Segmenter": "cnn_fct_tracker.core.detection.segmentation",
    "MotSequence": "cnn_fct_tracker.core.data.mot",
    "write_results": "cnn_fct_tracker.core.data.mot",
    "SynthConfig": "cnn_fct_tracker.core.data.synth",
    "generate": "cnn_fct_tracker.core.data.synth",
    "evaluate": "cnn_fct_tracker.core.data.evaluation",
    "track_sequence": "cnn_fct_tracker.core.runtime.pipeline",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'cnn_fct_tracker' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
