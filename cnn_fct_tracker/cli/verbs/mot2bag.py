# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct mot2bag``: write a MOTChallenge sequence as a rosbag2 (images, detections, ground truth)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core.data.mot import MotSequence, check_output
from ..options import sequence_inputs, terminate_as_exit

HELP = "write a MOTChallenge sequence as a rosbag2 (images, detections, gt)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequence", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--start-time", type=float, default=1.0, help="stamp of frame 1 in seconds")
    parser.add_argument("--frame-id", default="camera")
    parser.add_argument("--image-topic", default="/camera/image_raw")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--no-images", action="store_true", help="detections and ground truth only")
    parser.add_argument("--compressed", nargs="?", const="jpeg", choices=("jpeg", "png"), default=None,
                        help="images as sensor_msgs/CompressedImage on IMAGE_TOPIC/compressed (default codec: jpeg)")
    parser.add_argument("--jpeg-quality", type=int, default=95, help="1..100, with --compressed jpeg")


def run(args: argparse.Namespace) -> int:
    """Write the bag; print its folder."""
    from ...bags import BagOptions, mot2bag

    options = BagOptions(storage=args.storage, start_time=args.start_time, frame_id=args.frame_id,
                         image_topic=args.image_topic, max_frames=args.max_frames,
                         include_images=not args.no_images, compressed=args.compressed,
                         jpeg_quality=args.jpeg_quality)
    check_output(args.out, sequence_inputs(MotSequence(args.sequence)), folder=True, what="OUT_BAG")
    with terminate_as_exit():
        print(mot2bag(args.sequence, args.out, options))
    return 0
