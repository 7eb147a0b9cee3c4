# SPDX-License-Identifier: Apache-2.0
"""Bad sequence data through the command line (issue 10): a clear error naming the input, or a correct result.

Kinds: result and gt files ``eval`` never checked; frames that are missing, unreadable, directory-shaped,
truncated, of another size or of another extension (``track``, ``overlay``, ``mot2bag``); a sequence whose
images stop early; seqinfo fields out of range; det.txt beyond seqLength; exact duplicate detections.
Each refused run exits 2 with one line, no traceback, and changes nothing outside its own outputs.
"""

from __future__ import annotations

import configparser

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.cli import main
from cnn_fct_tracker.core.data.evaluation import evaluate
from cnn_fct_tracker.core.data.mot import (
    MAX_FRAME_RATE,
    MAX_IMAGE_SIDE,
    MAX_SEQUENCE_LENGTH,
    MIN_FRAME_RATE,
    MotFormatError,
    MotSequence,
    load_results,
    read_seqinfo,
)
from test.fault_tools import copy_sequence, refused, snapshot, tracked_result

FRAMES = 12


@pytest.fixture
def seq(synth_sequence, tmp_path):
    """Return a private 12-frame copy of the session's synthetic sequence (tests may damage it)."""
    return copy_sequence(synth_sequence, tmp_path / "data" / "SYNTH-TEST", frames=FRAMES)


@pytest.fixture
def result(seq, tmp_path):
    """Return a result file of ``seq`` from the tracker."""
    return tracked_result(seq, tmp_path)


def _set_seqinfo(seq, **values):
    parser = configparser.ConfigParser()
    parser.optionxform = str
    parser.read(seq / "seqinfo.ini")
    for key, value in values.items():
        parser["Sequence"][key] = str(value)
    with open(seq / "seqinfo.ini", "w") as handle:
        parser.write(handle)


# -- eval on result and gt files --------------------------------------------------------------
BAD_ROWS = {  # kind: (line appended or replacing, expected words)
    "nan": ("3,1,NaN,2,30,60,1,-1,-1,-1", "NaN"),
    "inf": ("3,1,inf,2,30,60,1,-1,-1,-1", "NaN or infinite"),
    "text": ("3,1,left,2,30,60,1,-1,-1,-1", "'left' is not a number"),
    "frame 0": ("0,1,1,2,30,60,1,-1,-1,-1", "positive integer"),
    "beyond seqLength": (f"{FRAMES + 1},1,1,2,30,60,1,-1,-1,-1", "beyond seqLength"),
    "non-integer id": ("3,1.5,1,2,30,60,1,-1,-1,-1", "not an integer"),
    "huge id": ("3,1e300,1,2,30,60,1,-1,-1,-1", "not an integer"),
}


@pytest.mark.parametrize("kind", sorted(BAD_ROWS) + ["duplicate id", "header", "another sequence"])
@pytest.mark.parametrize("which", ["results", "gt"])
def test_eval_refuses_malformed_result_and_gt_files(seq, result, tmp_path, capsys, kind, which):
    target = result if which == "results" else seq / "gt" / "gt.txt"
    lines = target.read_text().splitlines()
    if kind == "duplicate id":
        lines.append(lines[0])
        expected, line = "appears twice in frame", len(lines)
    elif kind == "header":
        lines.insert(0, "frame,id,left,top,width,height,conf,x,y,z" if which == "results"
                     else "frame,id,left,top,width,height,consider,class,visibility")
        expected, line = "not a number", 1
    elif kind == "another sequence":  # the results of a longer sequence
        first = lines[0].split(",")
        lines += [",".join([str(FRAMES + k)] + first[1:]) for k in range(1, 30)]
        expected, line = "beyond seqLength", len(lines) - 28
    else:
        row, expected = BAD_ROWS[kind]
        if which == "gt":
            row = ",".join(row.split(",")[:6] + ["1", "1", "1"])
        lines.append(row)
        line = len(lines)
    target.write_text("\n".join(lines) + "\n")
    message = refused(capsys, ["eval", seq, "--results", result.parent, "--json", tmp_path / "m.json"],
                      f"{target}:{line}", expected, trees=(tmp_path,), outputs=(tmp_path / "m.json",))
    assert "trackeval" not in message.lower()


def test_eval_scores_huge_ids_and_six_columns_as_the_plain_file(seq, result, tmp_path):
    plain = evaluate([seq], [result]).metrics["SYNTH-TEST"]
    rows = [line.split(",") for line in result.read_text().splitlines()]
    huge = tmp_path / "huge.txt"
    huge.write_text("".join(",".join([r[0], str(int(r[1]) * 10 ** 12)] + r[2:]) + "\n" for r in rows))
    six = tmp_path / "six.txt"
    six.write_text("".join(",".join(r[:6]) + "\n" for r in rows))
    assert evaluate([seq], [huge]).metrics["SYNTH-TEST"] == plain
    six_metrics = evaluate([seq], [six]).metrics["SYNTH-TEST"]
    assert six_metrics["MOTA"] == plain["MOTA"] and six_metrics["IDF1"] == plain["IDF1"]


@pytest.mark.parametrize("name", ["../../x", "a/b", "..", "/tmp/abs", "x\\y", ""])
def test_seqinfo_name_is_a_name_not_a_path(seq, result, tmp_path, capsys, name):
    _set_seqinfo(seq, name=name)
    refused(capsys, ["eval", seq, "--results", result, "--json", tmp_path / "m.json"],
            seq / "seqinfo.ini", "'name'", trees=(tmp_path.parent,), outputs=(tmp_path / "m.json",))


# -- frames ------------------------------------------------------------------------------------
def _damage(seq, kind) -> tuple[str, str]:
    """Damage frame 7 of ``seq``; return (file named in the error, reason)."""
    frame = seq / "img1" / "000007.jpg"
    if kind == "missing":
        frame.unlink()
        return str(frame), "missing"
    if kind == "directory":
        frame.unlink()
        frame.mkdir()
        return str(frame), "not a regular file"
    if kind == "not an image":
        frame.write_bytes(b"this is not a JPEG")
        return str(frame), "not a readable image"
    if kind == "empty":
        frame.write_bytes(b"")
        return str(frame), "not a readable image"
    if kind == "truncated jpeg":
        data = frame.read_bytes()
        frame.write_bytes(data[: len(data) // 2])
        return str(frame), "truncated"
    if kind == "other size":
        cv2.imwrite(str(frame), np.zeros((240, 320, 3), np.uint8))
        return str(frame), "320x240"
    if kind == "imExt mismatch":
        _set_seqinfo(seq, imExt=".png")
        return str(seq / "img1" / "000001.png"), ".jpg"
    raise AssertionError(kind)


FRAME_FAULTS = ["missing", "directory", "not an image", "empty", "truncated jpeg", "other size", "imExt mismatch"]


@pytest.mark.parametrize("kind", FRAME_FAULTS)
@pytest.mark.parametrize("command", ["track", "overlay", "mot2bag"])
def test_a_bad_frame_is_an_error_naming_it_never_a_shorter_run(seq, result, tmp_path, capsys, kind, command):
    if command == "mot2bag":
        pytest.importorskip("rosbags")
    named, reason = _damage(seq, kind)
    out = {"track": tmp_path / "out" / "r.txt", "overlay": tmp_path / "out" / "o.mp4",
           "mot2bag": tmp_path / "out" / "bag"}[command]
    argv = {"track": ["track", seq, "--out", out, "--components", "kalman,fct"],
            "overlay": ["overlay", seq, result, "--out", out],
            "mot2bag": ["mot2bag", seq, out]}[command]
    refused(capsys, argv, named, reason, trees=(tmp_path,), outputs=(out,), own=(tmp_path / "out",))
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []  # no temporaries left


def test_images_that_stop_early_are_named_with_the_frames_there(seq, tmp_path, capsys):
    for k in range(5, FRAMES + 1):
        (seq / "img1" / f"{k:06d}.jpg").unlink()
    out = tmp_path / "r.txt"
    refused(capsys, ["track", seq, "--out", out, "--components", "kalman,fct"], seq / "img1" / "000005.jpg",
            "only frames 1-4", "--max-frames 4", trees=(tmp_path,), outputs=(out,))
    assert main(["track", str(seq), "--out", str(out), "--components", "kalman,fct", "--max-frames", "4"]) == 0
    assert {int(line.split(",")[0]) for line in out.read_text().splitlines()} <= {1, 2, 3, 4}


def test_shared_mot17_with_only_its_first_frames_is_not_tracked_silently(shared_dir, tmp_path, capsys):
    roots = sorted((shared_dir / "data" / "mot17" / "train").glob("MOT17-*"))
    if not roots:
        pytest.skip("no MOT17 sequences in the shared data")
    sequence = MotSequence(roots[0])
    present = sum(1 for k in range(1, sequence.info.length + 1) if sequence.image_path(k).is_file())
    if present == sequence.info.length:
        pytest.skip("this MOT17 copy has every frame")
    out = tmp_path / "r.txt"
    refused(capsys, ["track", roots[0], "--out", out, "--components", "kalman,fct"],
            sequence.image_path(present + 1), f"--max-frames {present}", outputs=(out,))


# -- seqinfo fields, det.txt -------------------------------------------------------------------
@pytest.mark.parametrize("key, value", [
    ("seqLength", 0), ("seqLength", MAX_SEQUENCE_LENGTH + 1), ("seqLength", "1e3"),
    ("frameRate", "inf"), ("frameRate", "nan"), ("frameRate", "1e-9"), ("frameRate", MAX_FRAME_RATE * 2),
    ("imWidth", MAX_IMAGE_SIDE + 1), ("imHeight", -5), ("imDir", "../elsewhere"), ("imExt", "jpg"),
])
def test_seqinfo_fields_are_bounded(seq, tmp_path, capsys, key, value):
    _set_seqinfo(seq, **{key: value})
    out = tmp_path / "r.txt"
    refused(capsys, ["track", seq, "--out", out], seq / "seqinfo.ini", key, trees=(tmp_path,), outputs=(out,))


@pytest.mark.parametrize("command", ["track", "mot2bag"])
def test_det_txt_beyond_seqlength_is_refused(seq, tmp_path, capsys, command):
    if command == "mot2bag":
        pytest.importorskip("rosbags")
    _set_seqinfo(seq, seqLength=FRAMES - 2)
    lines = (seq / "det" / "det.txt").read_text().splitlines()
    line = next(k for k, row in enumerate(lines, start=1) if int(row.split(",")[0]) > FRAMES - 2)
    out = tmp_path / ("r.txt" if command == "track" else "bag")
    argv = ["track", seq, "--out", out] if command == "track" else ["mot2bag", seq, out]
    refused(capsys, argv, f"{seq / 'det' / 'det.txt'}:{line}", "beyond seqLength", trees=(tmp_path,),
            outputs=(out,))


def test_exact_duplicate_detections_are_dropped_with_a_counted_warning(seq, tmp_path, caplog):
    clean = tmp_path / "clean.txt"
    assert main(["track", str(seq), "--out", str(clean)]) == 0
    det = seq / "det" / "det.txt"
    rows = det.read_text().splitlines(keepends=True)
    det.write_text("".join(rows + rows))
    doubled = tmp_path / "doubled.txt"
    with caplog.at_level("WARNING"):  # the command line logs warnings to stderr; pytest captures them here
        assert main(["track", str(seq), "--out", str(doubled)]) == 0
    assert f"dropped {len(rows)} exact duplicate detection rows" in caplog.text and str(det) in caplog.text
    assert doubled.read_text() == clean.read_text()


# -- fuzzers -----------------------------------------------------------------------------------
VALUES = st.one_of(st.integers(-10, 10 ** 7), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.sampled_from(["", "x", "../x", "img1", ".jpg", "jpg", "1e400", " 25 ", "MOT17-02"]),
                   st.text(max_size=12))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.sampled_from(["name", "imDir", "frameRate", "seqLength", "imWidth", "imHeight",
                                        "imExt", "other"]), VALUES, max_size=8))
def test_seqinfo_fuzz_either_sane_or_the_documented_error(tmp_path_factory, fields):
    path = tmp_path_factory.mktemp("seqinfo") / "seqinfo.ini"
    text = "[Sequence]\n" + "".join(f"{k}={str(v).splitlines()[0] if str(v).splitlines() else ''}\n"
                                    for k, v in fields.items())
    path.write_text(text, encoding="utf-8")
    try:
        info = read_seqinfo(path)
    except MotFormatError as error:
        assert str(path) in str(error)
    else:
        assert 1 <= info.length <= MAX_SEQUENCE_LENGTH and MIN_FRAME_RATE <= info.frame_rate <= MAX_FRAME_RATE
        assert 1 <= info.width <= MAX_IMAGE_SIDE and 1 <= info.height <= MAX_IMAGE_SIDE
        assert "/" not in info.name and ".." not in info.name.split(".") and "/" not in info.image_dir


@settings(max_examples=80, deadline=None)
@given(st.lists(st.lists(st.sampled_from(["1", "2", "12", "13", "0", "-1", "1.5", "1e12", "nan", "x", ""]),
                         min_size=5, max_size=11).map(",".join), max_size=6))
def test_result_parser_fuzz_either_parses_or_names_file_and_line(tmp_path_factory, lines):
    path = tmp_path_factory.mktemp("fuzz") / "res.txt"
    path.write_text("\n".join(lines) + "\n")
    try:
        frames, ids, boxes, scores = load_results(path, max_frame=FRAMES)
    except MotFormatError as error:
        assert str(path) in str(error)
    else:
        assert ((frames >= 1) & (frames <= FRAMES)).all() and np.isfinite(boxes).all()
        pairs = set(zip(frames.tolist(), ids.tolist()))
        assert len(pairs) == len(frames)


def test_snapshot_sees_a_change(tmp_path):
    (tmp_path / "a").write_text("1")
    before = snapshot(tmp_path)
    (tmp_path / "a").write_text("2")
    assert snapshot(tmp_path) != before


def test_the_overlay_writer_refuses_a_frame_of_another_size_and_leaves_nothing(tmp_path):
    from cnn_fct_tracker.core.data.overlay import write_overlay_video

    frames = [(1, np.zeros((48, 64, 3), np.uint8)), (2, np.zeros((48, 64, 3), np.uint8)),
              (3, np.zeros((40, 64, 3), np.uint8))]
    with pytest.raises(MotFormatError, match="frame 3 is 64x40, the first frame 64x48"):
        write_overlay_video(tmp_path / "o.mp4", iter(frames), {}, 10.0)
    assert list(tmp_path.iterdir()) == []


def test_a_video_that_cannot_be_opened_is_one_line_naming_it(seq, tmp_path, capfd):
    import shutil

    shutil.rmtree(seq / "img1")
    (seq / "clip.mp4").write_bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    out = tmp_path / "r.txt"
    assert main(["track", str(seq), "--out", str(out), "--detector", "regions"]) == 2
    err = capfd.readouterr().err  # file-level: FFmpeg writes its own lines to the descriptor, not to sys.stderr
    assert err.splitlines() == [f"cnn-fct track: error: {seq / 'clip.mp4'}: video cannot be opened"], err
    assert not out.exists()
