# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct overlay``: draw a result file on the sequence's frames (mp4 or avi)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ...core.data.mot import MotFormatError, MotSequence, check_output, load_results
from ..options import sequence_inputs, terminate_as_exit

HELP = "draw a result file on the sequence's frames (mp4)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequence", type=Path)
    parser.add_argument("results", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--max-frames", type=int, default=None)


def tracks_by_frame(result_path: Path, max_frame: int | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Read a result file as ``frame -> (track_ids, boxes_tlwh)``, what the overlay draws.

    Strict: integer IDs unique in a frame; with ``max_frame`` (the sequence's seqLength) a later frame is an error.
    """
    frames, ids, boxes, _ = load_results(result_path, max_frame)
    return {int(f): (ids[frames == f], boxes[frames == f]) for f in np.unique(frames)}


def run(args: argparse.Namespace) -> int:
    """Write the video; print its path."""
    from ...core.data.overlay import write_overlay_video

    sequence = MotSequence(args.sequence)
    check_output(args.out, sequence_inputs(sequence) + [args.results])
    if Path(args.out).suffix.lower() not in (".mp4", ".avi"):
        raise ValueError(f"--out {args.out}: expected a .mp4 or .avi file name")
    by_frame = tracks_by_frame(args.results, sequence.info.length)
    if not sequence.has_images:
        raise MotFormatError(sequence.root, "sequence has no images to draw on")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    last = sequence.check_frames(args.max_frames)  # a missing frame is an error, never a shorter video
    with terminate_as_exit():
        path = write_overlay_video(args.out, sequence.frames(1, last), by_frame, sequence.info.frame_rate)
    print(path)
    return 0
