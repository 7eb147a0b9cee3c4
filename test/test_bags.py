# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import (  # noqa: E402
    DETECTIONS_TOPIC,
    GROUND_TRUTH_TOPIC,
    IMAGE_TOPIC,
    BagError,
    BagOptions,
    bag_topics,
    frame_stamp_ns,
    mot2bag,
    read_bag,
    typestore,
)
from cnn_fct_tracker.core.mot import MotSequence  # noqa: E402


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_mot2bag_round_trip(synth_sequence, tmp_path, storage):
    bag = mot2bag(synth_sequence, tmp_path / "bag", BagOptions(storage=storage, max_frames=5, frame_id="cam7"))
    assert bag_topics(bag) == {IMAGE_TOPIC: "sensor_msgs/msg/Image",
                               DETECTIONS_TOPIC: "vision_msgs/msg/Detection2DArray",
                               GROUND_TRUTH_TOPIC: "vision_msgs/msg/Detection2DArray"}
    store = typestore()
    sequence = MotSequence(synth_sequence)
    gt = sequence.ground_truth()
    messages = list(read_bag(bag))
    assert len(messages) == 15
    images = [m for m in messages if m.topic == IMAGE_TOPIC]
    assert [m.timestamp_ns for m in images] == [frame_stamp_ns(k, 25.0, 1.0) for k in range(1, 6)]
    image = store.deserialize_cdr(images[2].data, "sensor_msgs/msg/Image")
    assert (image.encoding, image.width, image.height, image.header.frame_id) == ("bgr8", 640, 480, "cam7")
    np.testing.assert_array_equal(image.data.reshape(480, 640, 3), sequence.read_frame(3))
    truth = store.deserialize_cdr([m for m in messages if m.topic == GROUND_TRUTH_TOPIC][0].data,
                                  "vision_msgs/msg/Detection2DArray")
    assert sorted(int(d.id) for d in truth.detections) == sorted(gt.ids[gt.frames == 1].tolist())
    assert (bag / "metadata.yaml").read_text().count("serialization_format: cdr") == 3


def test_mot2bag_refuses_to_overwrite_and_leaves_nothing_on_failure(synth_sequence, tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists"):
        mot2bag(synth_sequence, tmp_path / "exists")
    with pytest.raises(Exception):
        mot2bag(tmp_path / "no-such-sequence", tmp_path / "bag2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]


def test_truncated_bag_is_a_clear_error(synth_sequence, tmp_path):
    bag = mot2bag(synth_sequence, tmp_path / "bag", BagOptions(max_frames=3))
    data = next(bag.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(BagError, match=str(bag)):
        list(read_bag(bag))
    with pytest.raises(BagError, match="metadata.yaml"):
        list(read_bag(tmp_path))


@pytest.mark.parametrize("options", [dict(start_time=3e9), dict(start_time=float("nan")), dict(start_time=-1.0),
                                     dict(max_frames=0)])
def test_bag_options_are_bounded(options):
    with pytest.raises(ValueError, match="BagOptions"):
        BagOptions(**options)


def test_mot2bag_refuses_stamps_beyond_32_bit_seconds_and_missing_frames(synth_sequence, tmp_path):
    import shutil

    with pytest.raises(BagError, match="32-bit"):
        mot2bag(synth_sequence, tmp_path / "bag", BagOptions(start_time=2 ** 31 - 1.5))
    copy = tmp_path / "SEQ"
    shutil.copytree(synth_sequence, copy)
    (copy / "img1" / "000010.jpg").unlink()
    with pytest.raises(ValueError, match="000010.jpg"):
        mot2bag(copy, tmp_path / "bag")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SEQ"]
    assert mot2bag(copy, tmp_path / "bag", BagOptions(max_frames=9)).is_dir()
