# SPDX-License-Identifier: Apache-2.0
"""The switch analysis on hand-made scenes, each switch counted by hand."""

from __future__ import annotations

import numpy as np
import pytest
from cnn_fct_lab import switches
from cnn_fct_lab.cli import main as lab_main

from cnn_fct_tracker.core.data.evaluation import evaluate


def rows(spec):
    """(frames, ids, boxes) of ``{frame: {id: x}}``: 10 x 20 boxes at (x, 0)."""
    frames, ids, boxes = [], [], []
    for frame, by_id in spec.items():
        for identity, x in by_id.items():
            frames.append(frame), ids.append(identity), boxes.append([x, 0.0, 10.0, 20.0])
    return np.array(frames), np.array(ids), np.array(boxes, float).reshape(-1, 4)


def events_of(gt, tracks, undo_frames=3):
    return switches.switch_events(*rows(gt), *rows(tracks), undo_frames=undo_frames)


def test_a_one_frame_swap_in_a_crossing_is_two_take_overs_both_undone():
    gt = {f: {1: 0.0, 2: 100.0} for f in range(1, 6)}
    tracks = {f: {10: 0.0, 20: 100.0} for f in range(1, 6)}
    tracks[3] = {10: 100.0, 20: 0.0}  # frame 3: the two tracks swap people, frame 4 back
    events = events_of(gt, tracks)
    assert [(e.frame, e.gt_id, e.from_track, e.to_track, e.kind) for e in events] == [
        (3, 1, 10, 20, "take-over"), (3, 2, 20, 10, "take-over"),
        (4, 1, 20, 10, "return"), (4, 2, 10, 20, "return")]
    assert [e.undone for e in events] == [True, True, False, False]
    assert all(e.from_track_alive for e in events)
    assert switches.summary(events) == {"switches": 4, "take-over": 2, "new track": 0, "return": 2, "undone": 2,
                                        "from_track_alive": 4}


def test_a_lost_track_replaced_by_a_new_one_is_a_new_track_not_undone():
    gt = {f: {1: 10.0 * f} for f in range(1, 8)}
    tracks = {f: {5: 10.0 * f} for f in range(1, 4)}
    tracks.update({f: {6: 10.0 * f} for f in range(5, 8)})  # frame 4: no track; then track 6
    events = events_of(gt, tracks)
    assert [(e.frame, e.from_track, e.to_track, e.kind, e.from_track_alive, e.undone) for e in events] == [
        (5, 5, 6, "new track", False, False)]


def test_a_continuing_match_wins_over_a_better_overlap_and_misses_below_the_iou_are_not_matches():
    gt = {1: {1: 0.0}, 2: {1: 0.0}, 3: {1: 0.0}}
    # Track 8 overlaps exactly from frame 2 but track 7 (IoU 0.67 at x = 2) continues: no switch. Frame 3: track 7
    # is 9 px off (IoU 0.05): not a match, so person 1 goes to track 8, whose first person this is.
    tracks = {1: {7: 0.0}, 2: {7: 2.0, 8: 0.0}, 3: {7: 9.0, 8: 0.0}}
    events = events_of(gt, tracks)
    assert [(e.frame, e.from_track, e.to_track, e.kind) for e in events] == [(3, 7, 8, "new track")]


def test_undone_needs_the_reversal_within_the_window():
    gt = {f: {1: 0.0, 2: 100.0} for f in range(1, 10)}
    tracks = {f: {10: 0.0, 20: 100.0} for f in range(1, 10)}
    for f in (3, 4, 5):
        tracks[f] = {10: 100.0, 20: 0.0}  # swapped for three frames, back at 6
    assert [e.undone for e in events_of(gt, tracks, undo_frames=3)][:2] == [True, True]
    assert [e.undone for e in events_of(gt, tracks, undo_frames=2)][:2] == [False, False]
    with pytest.raises(ValueError, match="undo_frames must be >= 1"):
        events_of(gt, tracks, undo_frames=0)


def test_the_verb_counts_what_trackeval_counts_on_a_written_sequence(tmp_path, capsys):
    from cnn_fct_tracker.core.data.mot import SequenceInfo, write_seqinfo

    root = tmp_path / "SEQ-01"
    (root / "gt").mkdir(parents=True)
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(name="SEQ-01", frame_rate=25.0, length=5, width=640,
                                                     height=480, image_dir="img1", image_ext=".jpg"))
    gt = {f: {1: 0.0, 2: 100.0} for f in range(1, 6)}
    tracks = {f: {10: 0.0, 20: 100.0} for f in range(1, 6)}
    tracks[3] = {10: 100.0, 20: 0.0}
    (root / "gt" / "gt.txt").write_text("".join(f"{f},{i},{x},0,10,20,1,1,1\n" for f, d in gt.items()
                                                for i, x in d.items()))
    result = tmp_path / "SEQ-01.txt"
    result.write_text("".join(f"{f},{i},{x},0,10,20,1,-1,-1,-1\n" for f, d in tracks.items() for i, x in d.items()))
    assert lab_main(["switches", str(root), "--results", str(result), "--events", "--json",
                     str(tmp_path / "s.json")]) == 0
    out = capsys.readouterr().out
    assert "| SEQ-01 | 4 | 2 | 0 | 2 | 2 | 4 |" in out and "person 1 track 10 -> 20 (take-over" in out
    assert evaluate([root], [result]).metrics["SEQ-01"]["IDSW"] == 4  # TrackEval's count, the same switches
    assert lab_main(["switches", str(root), "--results", str(result), str(result)]) == 2  # one file per sequence
    beyond = tmp_path / "beyond.txt"
    beyond.write_text(result.read_text() + "99,10,0,0,10,20,1,-1,-1,-1\n")  # frame 99 of a 5-frame sequence
    capsys.readouterr()
    assert lab_main(["switches", str(root), "--results", str(beyond)]) == 2  # refused as eval refuses it
    assert "frame 99 is beyond seqLength=5" in capsys.readouterr().err
