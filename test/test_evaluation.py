# SPDX-License-Identifier: Apache-2.0
"""Tiny hand-computed cases, plus parity with TrackEval's official numbers.

The cases are in the manner of TrackEval's and py-motmetrics' tests; the parity is checked on the
MOT17 reference outputs in ../shared.
"""

import csv
import math

import pytest

from cnn_fct_tracker.core.data.evaluation import COMBINED, evaluate
from cnn_fct_tracker.core.data.mot import SequenceInfo, write_seqinfo

GT_ROWS = [  # two pedestrians far apart, three frames
    (1, 1, 0, 0, 10, 20), (2, 1, 0, 0, 10, 20), (3, 1, 0, 0, 10, 20),
    (1, 2, 100, 0, 10, 20), (2, 2, 100, 0, 10, 20), (3, 2, 100, 0, 10, 20),
]


def make_sequence(tmp_path, name="TINY", extra_gt=()):
    root = tmp_path / name
    (root / "gt").mkdir(parents=True)
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(name=name, frame_rate=1, length=3, width=200, height=100))
    lines = [f"{f},{i},{x},{y},{w},{h},1,1,1\n" for f, i, x, y, w, h in GT_ROWS]
    lines += [f"{f},{i},{x},{y},{w},{h},{c},{k},1\n" for f, i, x, y, w, h, c, k in extra_gt]
    (root / "gt" / "gt.txt").write_text("".join(lines))
    return root


def results(tmp_path, rows, name="res.txt"):
    path = tmp_path / name
    path.write_text("".join(f"{f},{i},{x},{y},{w},{h},1,-1,-1,-1\n" for f, i, x, y, w, h in rows))
    return path


def test_perfect_tracker(tmp_path):
    m = evaluate([make_sequence(tmp_path)], [results(tmp_path, GT_ROWS)]).metrics["TINY"]
    assert m["MOTA"] == 1.0 and m["IDF1"] == 1.0 and m["HOTA"] == pytest.approx(1.0)
    assert m["IDSW"] == 0 and m["FP"] == 0 and m["FN"] == 0 and m["MT"] == 2


def test_one_identity_switch_by_hand(tmp_path):
    rows = [r if not (r[0] == 3 and r[1] == 2) else (3, 3, 100, 0, 10, 20) for r in GT_ROWS]
    m = evaluate([make_sequence(tmp_path)], [results(tmp_path, rows)]).metrics["TINY"]
    assert m["IDSW"] == 1
    assert m["MOTA"] == pytest.approx(1 - 1 / 6)
    # IDTP 5 (gt1-1 three times, gt2-2 twice), IDFN 1, IDFP 1
    assert m["IDF1"] == pytest.approx(10 / 12)
    # DetA 1; AssA = (3*1 + 2*(2/3) + 1*(1/3)) / 6
    assert m["AssA"] == pytest.approx((3 + 4 / 3 + 1 / 3) / 6)
    assert m["HOTA"] == pytest.approx(math.sqrt((3 + 4 / 3 + 1 / 3) / 6))


def test_false_positive_and_miss_by_hand(tmp_path):
    rows = [r for r in GT_ROWS if not (r[0] == 3 and r[1] == 2)] + [(2, 9, 150, 50, 10, 20)]
    m = evaluate([make_sequence(tmp_path)], [results(tmp_path, rows)]).metrics["TINY"]
    assert (m["FP"], m["FN"]) == (1, 1)
    assert m["MOTA"] == pytest.approx(1 - 2 / 6)
    assert m["Recall"] == pytest.approx(5 / 6) and m["Precision"] == pytest.approx(5 / 6)


def test_distractors_removed_and_zero_marked_ignored(tmp_path):
    # A static person (class 7) covered by a prediction, and a zero-marked pedestrian nobody tracks.
    extra = [(1, 5, 50, 50, 10, 20, 1, 7), (1, 6, 170, 70, 10, 20, 0, 1)]
    rows = GT_ROWS + [(1, 4, 50, 50, 10, 20)]
    m = evaluate([make_sequence(tmp_path, extra_gt=extra)], [results(tmp_path, rows)]).metrics["TINY"]
    assert (m["FP"], m["FN"]) == (0, 0) and m["MOTA"] == 1.0


def test_combined_row_over_sequences(tmp_path):
    a, b = make_sequence(tmp_path, "A"), make_sequence(tmp_path, "B")
    rows_b = [r for r in GT_ROWS if r[1] == 1]
    res = evaluate([a, b], [results(tmp_path, GT_ROWS, "a.txt"), results(tmp_path, rows_b, "b.txt")]).metrics
    assert res["B"]["FN"] == 3 and res[COMBINED]["FN"] == 3
    assert res[COMBINED]["MOTA"] == pytest.approx(1 - 3 / 12)


@pytest.mark.slow
def test_parity_with_official_trackeval_numbers(shared_dir):
    reference = shared_dir / "data" / "eval_reference" / "MOT17-train"
    rows = {r["seq"]: r for r in csv.DictReader(open(reference / "trackeval_detailed.csv"))}
    names = sorted(n for n in rows if n != "COMBINED")
    sequences = [shared_dir / "data" / "mot17" / "train" / n for n in names]
    ours = evaluate(sequences, [reference / f"{n}.txt" for n in names]).metrics
    fields = {"HOTA": "HOTA___AUC", "DetA": "DetA___AUC", "AssA": "AssA___AUC", "MOTA": "MOTA", "MOTP": "MOTP",
              "IDF1": "IDF1", "IDSW": "IDSW", "FP": "CLR_FP", "FN": "CLR_FN", "Frag": "Frag", "MT": "MT",
              "ML": "ML", "Recall": "CLR_Re", "Precision": "CLR_Pr"}
    for name in names:
        for ours_key, ref_key in fields.items():
            assert ours[name][ours_key] == pytest.approx(float(rows[name][ref_key]), abs=5e-4), (name, ours_key)
