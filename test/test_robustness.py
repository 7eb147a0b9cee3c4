# SPDX-License-Identifier: Apache-2.0
"""Faults injected into a bag and played through the live five-node graph.

Every frame answered, every process alive, each fault counted once where it is handled.
"""


import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_lab.robustness import FaultPlan, inject_faults, live_fault_run  # noqa: E402

from cnn_fct_tracker.bags import DETECTIONS_TOPIC, IMAGE_TOPIC, BagOptions, mot2bag, read_bag, typestore  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from test.conftest import private_domain_environment  # noqa: E402

pytestmark = pytest.mark.slow


def test_inject_faults_writes_what_the_plan_says(tmp_path):
    root = generate(SynthConfig(name="F", num_frames=30, num_walkers=2, scenarios=()), tmp_path)
    bag = mot2bag(root, tmp_path / "bag", BagOptions(start_time=1.0))
    plan = FaultPlan(corrupt_image_frame=3, duplicate_stamp_frame=5, gap_frames=(8, 9), nan_detection_frame=12,
                     resize_from_frame=27, resize_scale=0.5, unsupported_encoding_frame=13, zero_size_frame=14,
                     out_of_order_frame=20, flood_frame=22, flood_count=500)
    expected = inject_faults(bag, tmp_path / "faulty", plan, frame_rate=25.0)
    store = typestore()
    images = [store.deserialize_cdr(m.data, m.msgtype) for m in read_bag(tmp_path / "faulty", [IMAGE_TOPIC])]
    detections = [store.deserialize_cdr(m.data, m.msgtype) for m in read_bag(tmp_path / "faulty", [DETECTIONS_TOPIC])]
    assert len(images) == len(detections) == expected["detection_messages"] == 30 - 2 + 1
    frames = [round((i.header.stamp.sec + i.header.stamp.nanosec * 1e-9 - 1.0) * 25) + 1 for i in images]
    assert frames == [1, 2, 3, 4, 5, 5, 6, 7, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 21, 20, 22, 23, 24, 25, 26,
                      27, 28, 29, 30]
    by_frame = dict(zip(frames, images))
    assert by_frame[3].step == 1 and by_frame[1].step == by_frame[1].width * 3
    assert by_frame[13].encoding == "yuv422" and (by_frame[14].width, by_frame[14].height) == (0, 0)
    assert (by_frame[27].width, by_frame[27].height) == (by_frame[1].width // 2, by_frame[1].height // 2)
    detections_by_frame = dict(zip(frames, detections))
    assert np.isnan(detections_by_frame[12].detections[-1].bbox.center.position.x)
    flood = len(detections_by_frame[22].detections)
    assert flood >= 500 and expected["expected_counters"]["detection_node.detections_over_limit"] == flood - 300


def test_fault_bag_through_the_live_graph_is_survived_and_accounted_for(tmp_path):
    env = private_domain_environment()
    result = live_fault_run(tmp_path, FaultPlan(), frames=80, env=env)
    assert result["checks"] == {name: True for name in result["checks"]}, result
    assert result["survived"], result
    assert result["tracks_out"] == result["detection_messages_in_bag"] == 80 - 5 + 1


def test_a_negative_soak_is_refused_before_the_out_dir_is_claimed(tmp_path, capsys):
    from cnn_fct_lab.cli import main

    assert main(["robustness", "--out-dir", str(tmp_path / "out"), "--soak-frames", "-5", "--no-live"]) == 2
    assert "--soak-frames must be >= 0 (0: no core soak), got -5" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # was: the folder made, holding only the marker
