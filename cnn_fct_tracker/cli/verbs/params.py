# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct params``: print (or write) the default ROS 2 params file of every node (``--method``: the method's)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core import config_io
from ...core.data.mot import check_output
from ...core.detection.detectors import DetectorConfig
from ...core.tracking.tracker import TrackerConfig

HELP = "print (or write) the default ROS 2 params file of every node"

PARAMS_HEADER = ("# Defaults of every stage, one section per node, written by `cnn-fct params` from the config\n"
                 "# dataclasses (a test checks they agree): the skeleton (Otsu regions, Kalman only, no model).\n"
                 "# Used by `cnn-fct graph` and `make demo`; `ros2 launch` reads config/method.yaml.\n")
METHOD_HEADER = ("# The paper's pipeline, what `ros2 launch cnn_fct_tracker pipeline.launch.py` runs by default: the\n"
                 "# store's CNN + SVM, Kalman + FCT + PSO + memory + OSNet at camera rate (core/runtime/method.py).\n"
                 "# Written by `cnn-fct params --method` (a test checks they agree). Needs the model store: make\n"
                 "# models (or cnn-fct models install --from DIR|URL, then cnn-fct train-detector --network\n"
                 "# yolox_nano --all --out ...); config/pipeline.yaml runs without models.\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--method", action="store_true",
                        help="the method's params file (config/method.yaml, what ros2 launch reads) instead of the "
                             "dataclass defaults (config/pipeline.yaml)")


def default_params_text() -> str:
    """Return the default params file: every stage's defaults."""
    from ...core.detection.segmentation import SegmentationConfig

    return config_io.params_file_text({"segmentation_node": SegmentationConfig(),
                                       "detection_node": DetectorConfig(),
                                       "tracker_node": TrackerConfig()}, PARAMS_HEADER)


def method_params_text() -> str:
    """Return the method's params file (:func:`cnn_fct_tracker.core.runtime.method.method_stages`)."""
    from ...core.runtime.method import method_stages

    return config_io.params_file_text(method_stages(), METHOD_HEADER)


def run(args: argparse.Namespace) -> int:
    """Write the file to ``--out``, or print it."""
    text = method_params_text() if args.method else default_params_text()
    if args.out:
        check_output(args.out)
        from ...core.data.mot import atomic_write_text
        atomic_write_text(args.out, text)
    else:
        print(text, end="")
    return 0
