# SPDX-License-Identifier: Apache-2.0
"""Injected faults in the core: bad detections counted, random streams and inputs survived.

ROS-free (runs without rclpy); the same faults through the tracker node are in test_faults_nodes.py.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.core.data.mot import MotFormatError, load_detections
from cnn_fct_tracker.core.detections import Detections, sanitize
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig


def test_sanitize_counts_every_kind_of_bad_detection():
    boxes = np.array([[np.nan, 0, 10, 10], [0, 0, -1, 10], [5000, 5000, 10, 10], [10, 10, 10, 20], [20, 20, 10, 20]])
    clean, report = sanitize(Detections.from_tlwh(boxes, np.array([0.5, 0.5, 0.5, 1.7, 0.4])), (640, 480), 1)
    assert (report.non_finite, report.too_small, report.outside_image, report.over_limit) == (1, 1, 1, 1)
    assert report.invalid == 3 and report.dropped == 4
    assert report.score_clipped == 1 and len(clean) == 1 and clean.scores.tolist() == [1.7]  # counted, not clipped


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
            assert tracker.track_count <= config.max_tracks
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
