# SPDX-License-Identifier: Apache-2.0
import os

import cv2
import numpy as np
import pytest

from cnn_fct_tracker.core.data.mot import (
    MotFormatError,
    MotSequence,
    SequenceInfo,
    load_detections,
    load_ground_truth,
    load_results,
    read_seqinfo,
    write_results,
    write_seqinfo,
)
from cnn_fct_tracker.core.detections import TrackOutputs


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_detections_unsorted_7_columns_are_sorted_by_frame(tmp_path):
    path = write(tmp_path / "det.txt", "3,-1,1,2,3,4,0.5\n1,-1,5,6,7,8,0.9\n1,-1,9,9,9,9,0.1\n")
    table = load_detections(path)
    assert table.frames.tolist() == [1, 1, 3]
    frame1 = table.frame(1)
    assert frame1.boxes_tlwh.tolist() == [[5, 6, 7, 8], [9, 9, 9, 9]]
    assert frame1.scores.tolist() == [0.9, 0.1]
    assert len(table.frame(2)) == 0


def test_detections_mot15_10_columns(tmp_path):
    path = write(tmp_path / "det.txt", "1,-1,428,98,104,236,117.87,4.13,1.86,0\n")
    table = load_detections(path)
    assert table.scores.tolist() == [117.87]


def test_ground_truth_9_and_10_columns(tmp_path):
    gt17 = load_ground_truth(write(tmp_path / "a.txt", "2,5,1,2,3,4,0,7,0.25\n1,3,1,2,3,4,1,1,1\n"))
    assert gt17.frames.tolist() == [1, 2]
    assert gt17.ids.tolist() == [3, 5]
    assert gt17.consider.tolist() == [True, False]
    assert gt17.class_ids.tolist() == [1, 7]
    assert gt17.visibility.tolist() == [1.0, 0.25]
    gt15 = load_ground_truth(write(tmp_path / "b.txt", "1,1,88,99,61.08,218.56,1,4.48,5.50,0\n"))
    assert gt15.class_ids.tolist() == [-1] and gt15.columns == 10


@pytest.mark.parametrize("text, line, reason", [
    ("1,-1,1,2,3,4,0.5\n1,-1,1,2,3\n", 2, "columns"),
    ("1,-1,1,2,3,4,abc\n", 1, "'abc' is not a number"),
    ("0,-1,1,2,3,4,0.5\n", 1, "positive integer"),
    ("1.5,-1,1,2,3,4,0.5\n", 1, "positive integer"),
    ("1,-1,1,2,-3,4,0.5\n", 1, "negative box size"),
    ("1,-1,nan,2,3,4,0.5\n", 1, "NaN"),
    ("1,-1,1,2,3,4,0.5\n1,-1,1e308,2,1e308,4,0.5\n", 2, "beyond 1e+07 pixels"),  # finite, its right edge is not
    ("1,-1,1,2,3,4,0.5\n1,-1,1,2,3,4,0.5,1,1,1\n", 2, "earlier lines"),
])
def test_malformed_detection_lines_name_file_line_and_reason(tmp_path, text, line, reason):
    path = write(tmp_path / "det.txt", text)
    with pytest.raises(MotFormatError) as info:
        load_detections(path)
    assert info.value.line_number == line
    assert str(path) in str(info.value) and reason in str(info.value)


def test_a_byte_order_mark_is_no_value_and_bad_ids_are_named_plainly(tmp_path):
    table = load_detections(write(tmp_path / "det.txt", "\ufeff1,-1,1,2,3,4,0.5\r\n2,-1,1,2,3,4,0.5\r\n"))
    assert table.frames.tolist() == [1, 2]  # as without the mark (Windows editors write one), CRLF too
    with pytest.raises(MotFormatError, match=r"ID 1\.5 is not an integer"):
        load_ground_truth(write(tmp_path / "gt.txt", "1,1.5,1,2,3,4,1,1,1\n"))


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(MotFormatError, match="not found"):
        load_detections(tmp_path / "nope.txt")


def test_seqinfo_round_trip_and_errors(tmp_path):
    info = SequenceInfo(name="S", frame_rate=25, length=3, width=64, height=48)
    write_seqinfo(tmp_path / "seqinfo.ini", info)
    assert read_seqinfo(tmp_path / "seqinfo.ini") == info
    write(tmp_path / "bad.ini", "[Sequence]\nname=S\nframeRate=25\n")
    with pytest.raises(MotFormatError, match="seqLength"):
        read_seqinfo(tmp_path / "bad.ini")
    write(tmp_path / "bad2.ini", "[Sequence]\nname=S\nframeRate=x\nseqLength=1\nimWidth=1\nimHeight=1\n")
    with pytest.raises(MotFormatError, match="frameRate"):
        read_seqinfo(tmp_path / "bad2.ini")
    for key, value in (("frameRate", "0"), ("frameRate", "nan"), ("imWidth", "-3"), ("seqLength", "0")):
        fields = {"name": "S", "frameRate": "25", "seqLength": "3", "imWidth": "64", "imHeight": "48", key: value}
        write(tmp_path / "zero.ini", "[Sequence]\n" + "".join(f"{k}={v}\n" for k, v in fields.items()))
        with pytest.raises(MotFormatError, match=f"key '{key}' = '{value}' is not positive"):
            read_seqinfo(tmp_path / "zero.ini")
    (tmp_path / "bom.ini").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "seqinfo.ini").read_bytes())
    assert read_seqinfo(tmp_path / "bom.ini") == info
    (tmp_path / "binary.ini").write_bytes(b"[Sequence]\nname=\xf2\xff\n")
    with pytest.raises(MotFormatError, match="not UTF-8 text") as error:
        read_seqinfo(tmp_path / "binary.ini")
    assert str(tmp_path / "binary.ini") in str(error.value)


def _tiny_sequence(tmp_path, frames=3, video=False):
    root = tmp_path / "SEQ"
    root.mkdir()
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(name="SEQ", frame_rate=10, length=frames, width=64, height=48))
    images = [np.full((48, 64, 3), 40 * (k + 1), np.uint8) for k in range(frames)]
    if video:
        writer = cv2.VideoWriter(str(root / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
        for image in images:
            writer.write(image)
        writer.release()
    else:
        (root / "img1").mkdir()
        for k, image in enumerate(images, start=1):
            cv2.imwrite(str(root / "img1" / f"{k:06d}.jpg"), image)
    return root


def test_frames_are_read_lazily_from_images(tmp_path):
    sequence = MotSequence(_tiny_sequence(tmp_path))
    frames = sequence.frames()
    index, image = next(frames)
    assert index == 1 and image.shape == (48, 64, 3) and abs(int(image.mean()) - 40) <= 2
    assert [i for i, _ in frames] == [2, 3]
    assert sequence.available_frames() == 3


def test_missing_frame_is_an_error(tmp_path):
    root = _tiny_sequence(tmp_path)
    (root / "img1" / "000002.jpg").unlink()
    with pytest.raises(MotFormatError, match="frame 2 missing"):
        list(MotSequence(root).frames())


def test_video_as_a_sequence(tmp_path):
    sequence = MotSequence(_tiny_sequence(tmp_path, video=True))
    assert sequence.video_path.name == "clip.avi"
    frames = list(sequence.frames(2, 3))
    assert [i for i, _ in frames] == [2, 3]
    assert abs(int(frames[0][1].mean()) - 80) <= 4


def test_results_written_atomically_and_read_back(tmp_path):
    outputs = TrackOutputs(np.array([7, 9]), np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]),
                           np.array([0.5, 1.0]), np.array([0, 0]))
    path = tmp_path / "out" / "res.txt"
    write_results(path, [(1, outputs), (2, outputs)])
    frames, ids, boxes, scores = load_results(path)
    assert frames.tolist() == [1, 1, 2, 2] and ids.tolist() == [7, 9, 7, 9]
    np.testing.assert_allclose(boxes[1], [5, 6, 7, 8])
    assert [p.name for p in path.parent.iterdir()] == ["res.txt"]  # no temporary left behind
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # not the private 0600 of a temp file


def test_an_existing_file_keeps_its_mode_and_a_failed_write_leaves_it(tmp_path, monkeypatch):
    from cnn_fct_tracker.core.data.mot import atomic_write_text

    path = tmp_path / "res.txt"
    path.write_text("old")
    path.chmod(0o600)
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and path.stat().st_mode & 0o777 == 0o600
    monkeypatch.setattr(os, "replace", lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(path, "newer")
    assert path.read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["res.txt"]


def test_check_output_refuses_what_cannot_or_must_not_be_written(tmp_path):
    from cnn_fct_tracker.core.data.mot import check_output

    (tmp_path / "file").write_text("x")
    (tmp_path / "folder").mkdir()
    for path, reason in ((tmp_path / "file" / "out.txt", "is a file"), (tmp_path / "file" / "a" / "b.txt", "is a file"),
                         (tmp_path / "folder", "is a directory"), (tmp_path / "file", "inputs")):
        with pytest.raises(ValueError, match=reason) as error:
            check_output(path, [tmp_path / "file"])
        assert str(path) in str(error.value)
    with pytest.raises(ValueError, match="inputs"):
        check_output(tmp_path / "folder" / "x.jpg", [tmp_path / "folder"])
    os.link(tmp_path / "file", tmp_path / "hard")
    (tmp_path / "soft").symlink_to(tmp_path / "file")
    for alias in ("hard", "soft"):
        with pytest.raises(ValueError, match="inputs"):
            check_output(tmp_path / alias, [tmp_path / "file"])
    fresh = tmp_path / "new" / "deeper" / "r.txt"
    assert check_output(fresh, [tmp_path / "file"]) == fresh
    assert not (tmp_path / "new").exists()  # checking creates nothing


def test_frames_are_checked_before_use(tmp_path):
    root = _tiny_sequence(tmp_path, frames=4)
    sequence = MotSequence(root)
    assert sequence.check_frames() == 4 and sequence.check_frames(2) == 2
    (root / "img1" / "000003.jpg").unlink()
    with pytest.raises(MotFormatError, match="only frames 1-2 are there"):
        sequence.check_frames()
    assert sequence.check_frames(2) == 2
    (root / "img1" / "000002.jpg").write_bytes((root / "img1" / "000001.jpg").read_bytes()[:-200])
    with pytest.raises(MotFormatError, match="000002.jpg: frame 2 is truncated"):
        sequence.read_frame(2)


def test_detections_and_ground_truth_beyond_seqlength_or_with_duplicate_ids(tmp_path):
    det = write(tmp_path / "det.txt", "1,-1,1,2,3,4,0.5\n1,-1,1,2,3,4,0.5\n4,-1,1,2,3,4,0.5\n")
    assert load_detections(det).frames.tolist() == [1, 4]  # the exact duplicate is dropped
    with pytest.raises(MotFormatError, match=r"det.txt:3: frame 4 is beyond seqLength=3"):
        load_detections(det, max_frame=3)
    gt = write(tmp_path / "gt.txt", "1,5,1,2,3,4,1,1,1\n2,5,1,2,3,4,1,1,1\n1,5,9,9,3,4,1,1,1\n")
    with pytest.raises(MotFormatError, match=r"gt.txt:3: ID 5 appears twice in frame 1 \(also on line 1\)"):
        load_ground_truth(gt)


def test_a_percent_sign_in_seqinfo_is_a_character_not_an_interpolation(tmp_path):
    from cnn_fct_tracker.core.data.mot import read_seqinfo

    path = tmp_path / "seqinfo.ini"
    path.write_text("[Sequence]\nname=A%B\nimDir=img1\nframeRate=%\nseqLength=3\nimWidth=10\nimHeight=10\n")
    with pytest.raises(MotFormatError, match="frameRate"):
        read_seqinfo(path)
