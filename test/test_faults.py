"""Injected faults: every input frame still gets exactly one output, and the counters say what happened."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.core.detections import Detections, sanitize
from cnn_fct_tracker.core.mot import MotFormatError, load_detections
from cnn_fct_tracker.core.tracker import Tracker, TrackerConfig

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from test.test_nodes import header, paired_tracker, ros  # noqa: E402,F401  (the fixture)


def test_sanitize_counts_every_kind_of_bad_detection():
    boxes = np.array([[np.nan, 0, 10, 10], [0, 0, -1, 10], [5000, 5000, 10, 10], [10, 10, 10, 20], [20, 20, 10, 20]])
    clean, report = sanitize(Detections.from_tlwh(boxes, np.array([0.5, 0.5, 0.5, 1.7, 0.4])), (640, 480), 1)
    assert (report.non_finite, report.too_small, report.outside_image, report.over_limit) == (1, 1, 1, 1)
    assert report.invalid == 3 and report.dropped == 4
    assert report.score_clipped == 1 and len(clean) == 1 and clean.scores.tolist() == [1.0]


def test_tracker_node_survives_injected_faults_and_accounts_for_every_frame(ros):  # noqa: F811
    tracker, images, detections, received = paired_tracker(
        ros, Parameter("image_depth", value=50), Parameter("max_detections", value=100),
        Parameter("min_hits", value=1))

    small, large = np.zeros((48, 64, 3), np.uint8), np.zeros((96, 128, 3), np.uint8)
    person = [[10.0, 10.0, 10.0, 20.0]]
    frames = [  # (frame number, image, boxes, scores, what is special)
        (0, small, person, [0.9], None),
        (1, small, person, [0.9], "corrupt image"),
        (2, small, person + [[np.nan, 1, 2, 3]], [0.9, 0.9], "nan box"),
        (2, small, person, [0.9], "duplicate stamp"),
        (6, small, person, [0.9], "gap of 3 frames"),
        (5, small, person, [0.9], "out of order"),
        (7, large, person, [0.9], "resolution change"),
        (8, large, [[float(i % 100), 5.0, 4.0, 8.0] for i in range(2000)], [0.5] * 2000, "2000 detections"),
    ]
    for number, pixels, boxes, scores, fault in frames:
        image = conv.numpy_to_image(pixels, "bgr8", header(number))
        if fault == "corrupt image":
            image.step = 1
        message = Detection2DArray(header=header(number))
        message.detections = conv.detections_to_msg(
            Detections.from_tlwh(np.array(boxes), np.array(scores)), header(number)).detections
        if fault != "duplicate stamp":
            images.publish(image)
        detections.publish(message)
    assert ros.spin_until(lambda: len(received) == len(frames)), tracker.counters
    c = tracker.counters
    assert c["detections_in"] == c["tracks_out"] == len(frames)
    assert c["invalid_detections"] == 1 and c["duplicate_stamps"] == 1 and c["gaps"] == 1
    assert c["stale_stamps"] == 1 and c["resolution_changes"] == 1 and c["detections_over_limit"] == 1900
    assert len(received[5].detections) == 0  # the out-of-order frame is answered, empty
    assert [m.header.stamp for m in received] == [header(f[0]).stamp for f in frames]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.tuples(st.floats(-50, 700), st.floats(-50, 500), st.floats(-5, 120),
                                   st.floats(-5, 200), st.floats(-0.5, 1.5)), max_size=25), min_size=1, max_size=30),
       st.integers(0, 3))
def test_tracker_on_random_streams_keeps_its_invariants(stream, seed):
    config = TrackerConfig(max_tracks=40, seed=seed)

    def run():
        tracker, outputs = Tracker(config), []
        for frame in stream:
            rows = np.array(frame, float).reshape(-1, 5)
            out = tracker.update(Detections.from_tlwh(rows[:, :4], rows[:, 4]))
            assert len(set(out.track_ids.tolist())) == len(out)  # unique within a frame
            assert np.isfinite(out.boxes_tlwh).all() and np.isfinite(out.scores).all()
            assert len(tracker.tracks) <= config.max_tracks
            outputs.append((out.track_ids.tolist(), out.boxes_tlwh.round(6).tolist()))
        return outputs

    assert run() == run()  # same input and seed, same output


@settings(max_examples=80, deadline=None)
@given(st.lists(st.text(alphabet="0123456789.,-eE naNif\t", max_size=40), max_size=6))
def test_parser_either_parses_or_raises_the_documented_error(tmp_path_factory, lines):
    path = tmp_path_factory.mktemp("fuzz") / "det.txt"
    path.write_text("\n".join(lines) + "\n")
    try:
        table = load_detections(path)
    except MotFormatError as error:
        assert str(path) in str(error)
    else:
        assert np.isfinite(table.boxes_tlwh).all() and (table.frames >= 1).all()
