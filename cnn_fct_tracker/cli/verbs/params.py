# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct params``: print (or write) the default ROS 2 params file of every node."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core import config_io
from ...core.data.mot import check_output
from ...core.detection.detectors import DetectorConfig
from ...core.tracking.tracker import TrackerConfig

HELP = "print (or write) the default ROS 2 params file of every node"

PARAMS_HEADER = ("# Defaults of every stage, one section per node, written by `cnn-fct params` from the config\n"
                 "# dataclasses (a test checks they agree). Used by `ros2 launch`, `cnn-fct graph` and `make demo`.\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out", type=Path, default=None)


def default_params_text() -> str:
    """Return the default params file: every stage's defaults."""
    from ...core.detection.segmentation import SegmentationConfig

    return config_io.params_file_text({"segmentation_node": SegmentationConfig(),
                                       "detection_node": DetectorConfig(),
                                       "tracker_node": TrackerConfig()}, PARAMS_HEADER)


def run(args: argparse.Namespace) -> int:
    """Write the file to ``--out``, or print it."""
    text = default_params_text()
    if args.out:
        check_output(args.out)
        from ...core.data.mot import atomic_write_text
        atomic_write_text(args.out, text)
    else:
        print(text, end="")
    return 0
