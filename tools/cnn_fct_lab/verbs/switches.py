# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab switches``: what each identity switch of a result is (take-over, new track, return), per sequence."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cnn_fct_tracker.core.data.mot import atomic_write_text

from .. import switches

HELP = "classify the identity switches of result files: take-overs, new tracks, returns, and which were undone"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequences", nargs="+", type=Path, help="MOTChallenge sequence folders with gt")
    parser.add_argument("--results", nargs="+", type=Path, required=True,
                        help="one result file per sequence, in the same order")
    parser.add_argument("--undo-frames", type=int, default=3,
                        help="a switch reversed within this many frames counts as undone")
    parser.add_argument("--events", action="store_true", help="also list every switch")
    parser.add_argument("--json", type=Path, default=None, help="write the counts and events there")


def run(args: argparse.Namespace) -> int:
    """Print one row of counts per sequence and their sum."""
    if len(args.sequences) != len(args.results):
        raise ValueError(f"--results: {len(args.results)} files for {len(args.sequences)} sequences; give one each")
    if args.undo_frames < 1:
        raise ValueError(f"--undo-frames must be >= 1, got {args.undo_frames}")
    rows, listed = {}, {}
    for sequence, result in zip(args.sequences, args.results):
        events = switches.sequence_switches(sequence, result, undo_frames=args.undo_frames)
        rows[sequence.name], listed[sequence.name] = switches.summary(events), events
    rows["all"] = {key: sum(row[key] for row in rows.values()) for key in next(iter(rows.values()))}
    columns = list(rows["all"])
    print("| sequence | " + " | ".join(columns) + " |\n|---" * 1 + "|---" * len(columns) + "|")
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(str(row[c]) for c in columns) + " |")
    if args.events:
        for name, events in listed.items():
            for e in events:
                print(f"{name} frame {e.frame}: person {e.gt_id} track {e.from_track} -> {e.to_track} ({e.kind}"
                      f"{', left track still there' if e.from_track_alive else ''}{', undone' if e.undone else ''})")
    if args.json is not None:
        atomic_write_text(args.json, json.dumps({"counts": rows, "events": {
            name: [e.__dict__ for e in events] for name, events in listed.items()}}, indent=2))
    return 0
