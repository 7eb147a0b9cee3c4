# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct track``: track a sequence's detections, write MOTChallenge results."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ...core.data.mot import MotSequence, check_output, write_results
from ...progress import progress
from ..options import add_tracker_options, detector_config, sequence_inputs, tracker_config

HELP = "track a sequence's detections, write MOTChallenge results"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequence", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--max-frames", type=int, default=None)
    add_tracker_options(parser)


def run(args: argparse.Namespace) -> int:
    """Track; print the result file and the median times."""
    from ...core.runtime.pipeline import track_sequence

    sequence = MotSequence(args.sequence)
    check_output(args.out, sequence_inputs(sequence) + [args.config, args.model, args.reid_model])
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    tracker, detector = tracker_config(args), detector_config(args)
    total = sequence.info.length if args.max_frames is None else min(args.max_frames, sequence.info.length)
    with progress(total, f"track {sequence.name}") as bar:
        tracked = track_sequence(sequence, tracker, detector, max_frames=args.max_frames, on_frame=bar.update_to)
    write_results(args.out, tracked.rows)
    median = float(np.median(tracked.tracker_ms)) if len(tracked.tracker_ms) else 0.0
    detector_ms = float(np.median(tracked.detector_ms)) if len(tracked.detector_ms) else 0.0
    print(f"{args.out}: {len(tracked.rows)} frames, tracker median {median:.3f} ms/frame, "
          f"detector median {detector_ms:.3f} ms/frame")
    return 0
