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
    BagTopic,
    Playback,
    bag_info,
    bag_topics,
    frame_stamp_ns,
    mot2bag,
    parse_remaps,
    parse_topic_list,
    read_bag,
    recorded_qos,
    select_topics,
    typestore,
)
from cnn_fct_tracker.core.data.mot import MotSequence  # noqa: E402
from test import bag_tools  # noqa: E402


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


def test_mot2bag_without_the_images_or_files_it_would_write_says_so(synth_sequence, tmp_path, caplog):
    import shutil

    copy = tmp_path / "SEQ"
    shutil.copytree(synth_sequence, copy)
    shutil.rmtree(copy / "img1")
    with pytest.raises(BagError, match="no images to write .*--no-images"):
        mot2bag(copy, tmp_path / "bag")  # asked for images: never a bag silently without them
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SEQ"]
    (copy / "det" / "det.txt").unlink()
    bag = mot2bag(copy, tmp_path / "bag", BagOptions(include_images=False))
    assert set(bag_topics(bag)) == {GROUND_TRUTH_TOPIC}
    assert any(f"no det/det.txt, so the bag has no {DETECTIONS_TOPIC} topic" in r.getMessage() for r in caplog.records)
    (copy / "gt" / "gt.txt").unlink()
    with pytest.raises(BagError, match="nothing to write"):
        mot2bag(copy, tmp_path / "bag2", BagOptions(include_images=False))
    assert not (tmp_path / "bag2").exists()


# --- reading what other tools write: bare files, recorded QoS, lazily -----------------------------------------

def test_a_bare_mcap_reads_like_its_folder(tmp_path):
    folder = bag_tools.write_bag(tmp_path / "bag")
    expected = [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in read_bag(folder)]
    bare = bag_tools.bare_mcap(folder)
    assert not folder.exists() and bare.suffix == ".mcap"
    assert [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in read_bag(bare)] == expected
    assert len(expected) == 20 and expected[0][2] == bag_tools.START_NS
    assert bag_topics(bare) == {bag_tools.IMAGE: "sensor_msgs/msg/Image", bag_tools.CHATTER: "std_msgs/msg/String",
                                bag_tools.TF: "tf2_msgs/msg/TFMessage", bag_tools.MADE_UP: bag_tools.MADE_UP_TYPE}
    only = list(read_bag(bare, [bag_tools.CHATTER], start_ns=bag_tools.START_NS + 2 * bag_tools.STEP_NS))
    assert [typestore().deserialize_cdr(m.data, m.msgtype).data for m in only] == ["hello 2", "hello 3", "hello 4"]
    assert list(read_bag(bare, ["/not_there"])) == []  # a filter matching nothing reads nothing, not everything


@pytest.mark.parametrize("bare", [False, True])
def test_recorded_qos_is_read_from_metadata_and_from_a_bare_mcap(tmp_path, bare):
    offered = {bag_tools.CHATTER: [bag_tools.qos("best_effort", "transient_local")],
               bag_tools.TF: [bag_tools.qos("reliable", "transient_local"), bag_tools.qos("reliable", "volatile")]}
    bag = bag_tools.write_bag(tmp_path / "bag", offered=offered)
    info = bag_info(bag_tools.bare_mcap(bag) if bare else bag)
    assert info[bag_tools.CHATTER] == BagTopic(bag_tools.CHATTER, "std_msgs/msg/String", 5, "best_effort",
                                               "transient_local")
    assert (info[bag_tools.TF].reliability, info[bag_tools.TF].durability) == ("reliable", "volatile")
    assert (info[bag_tools.IMAGE].reliability, info[bag_tools.IMAGE].durability) == (None, None)


def test_mot2bag_records_no_qos_so_players_fall_back(synth_sequence, tmp_path):
    bag = mot2bag(synth_sequence, tmp_path / "bag", BagOptions(max_frames=2))
    assert {(t.reliability, t.durability) for t in bag_info(bag).values()} == {(None, None)}


def test_recorded_qos_reduces_the_offers_as_ros2_bag_play_does():
    from rosbags.interfaces import QosReliability

    q = bag_tools.qos
    assert recorded_qos([]) == (None, None)
    assert recorded_qos([q("reliable", "transient_local")] * 2) == ("reliable", "transient_local")
    assert recorded_qos([q("reliable", "transient_local"), q("best_effort", "volatile")]) == ("best_effort",
                                                                                              "volatile")
    assert recorded_qos([q("system_default", "system_default")]) == (None, None)
    assert recorded_qos([q("reliable", "volatile")._replace(reliability=QosReliability.UNKNOWN)]) == (None,
                                                                                                     "volatile")


def test_reading_is_lazy_a_damaged_end_shows_only_when_reached(tmp_path):
    bag = bag_tools.bare_mcap(bag_tools.write_bag(tmp_path / "bag", count=8, size=(640, 480),
                                                  topics=(bag_tools.IMAGE,)))
    bag_tools.corrupt_last_chunk(bag)
    stream = read_bag(bag)
    assert next(stream).timestamp_ns == bag_tools.START_NS  # an eager reader would fail here
    stream.close()
    playback = Playback(bag, [bag_tools.IMAGE])
    assert [m.timestamp_ns for m in playback.due(bag_tools.STEP_NS)] == [bag_tools.START_NS,
                                                                         bag_tools.START_NS + bag_tools.STEP_NS]
    with pytest.raises(BagError, match=str(bag)):
        list(playback.due(1e18))
    playback.close()


def test_reading_holds_a_chunk_not_the_bag(tmp_path):
    import tracemalloc

    bag = bag_tools.write_bag(tmp_path / "bag", count=40, size=(640, 480), topics=(bag_tools.IMAGE,))
    size = sum(f.stat().st_size for f in bag.iterdir())
    tracemalloc.start()
    try:
        count = sum(1 for _ in Playback(bag, [bag_tools.IMAGE]).due(1e18))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert count == 40 and size > 35e6
    assert peak < size / 4, (peak, size)  # measured ~6.5 MB: one chunk (~2 frames) and its copies, of 37 MB


def test_playback_sleep_is_the_wall_time_to_the_next_message_within_its_bounds(tmp_path):
    from cnn_fct_tracker.bags import PLAYER_SLEEP_S

    bag = bag_tools.write_bag(tmp_path / "bag", count=3, topics=(bag_tools.CHATTER,))  # 100 ms apart
    playback = Playback(bag, [bag_tools.CHATTER])
    assert playback.sleep_s(0, 1.0) == PLAYER_SLEEP_S[0]  # the first is due now
    assert len(list(playback.due(0))) == 1
    assert playback.sleep_s(40_000_000, 1.0) == pytest.approx(0.06)  # 60 ms of bag time left, at rate 1
    assert playback.sleep_s(40_000_000, 4.0) == pytest.approx(0.015)  # ... at rate 4
    assert playback.sleep_s(0, 0.5) == PLAYER_SLEEP_S[1]  # 200 ms of wall time: woken at the cap, to look again
    assert playback.sleep_s(150_000_000, 1.0) == PLAYER_SLEEP_S[0]  # overdue
    list(playback.due(1e12))
    assert playback.exhausted and playback.sleep_s(1e12, 1.0) == PLAYER_SLEEP_S[0]
    playback.close()


def test_playback_schedule_offset_and_rewind(tmp_path):
    bag = bag_tools.write_bag(tmp_path / "bag", topics=(bag_tools.CHATTER, bag_tools.MADE_UP))
    playback = Playback(bag, [bag_tools.CHATTER], start_offset_ns=150_000_000)
    assert playback.start_ns == bag_tools.START_NS + 150_000_000
    assert list(playback.due(49_999_999)) == []  # message 2 is 50 ms after the start
    assert [m.timestamp_ns - bag_tools.START_NS for m in playback.due(50_000_000)] == [200_000_000]
    assert [m.topic for m in playback.due(1e12)] == [bag_tools.CHATTER] * 2 and playback.exhausted
    playback.rewind()
    assert not playback.exhausted and len(list(playback.due(1e12))) == 3
    with pytest.raises(BagError, match="beyond the last message"):
        Playback(bag, [bag_tools.CHATTER], start_offset_ns=10**9)
    with pytest.raises(BagError, match="holds no messages"):
        Playback(bag, ["/nothing"])


@pytest.mark.parametrize("name, content, named", [
    ("missing", None, "no such bag"), ("notes.txt", b"x", "not a bag"),
    ("fake.mcap", b"not an mcap at all, really", "cannot read bag"), ("empty.mcap", b"", "cannot read bag"),
    ("folder", "dir", "not a rosbag2 folder")])
def test_not_a_bag_is_one_error_naming_the_path(tmp_path, name, content, named):
    path = tmp_path / name
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    for read in (bag_info, lambda x: list(read_bag(x)), lambda x: Playback(x, ["/a"])):
        with pytest.raises(BagError, match=named) as error:
            read(path)
        assert str(path) in str(error.value)


def test_topic_filter_and_remap_entries_are_parsed_and_checked():
    assert parse_topic_list("") == [] and parse_topic_list(" /a , b,") == ["/a", "/b"]
    assert parse_remaps("/a:=/x, b:=y") == {"/a": "/x", "/b": "y"}
    for text in ("a b", "a=1", "/"):
        with pytest.raises(ValueError, match=f"topics entry {text!r}"):
            parse_topic_list(text)
    for text in ("/a", "/a:=", ":=/b", "/a:=/b:=/c"):
        with pytest.raises(ValueError, match=f"remap entry {text!r} is not FROM:=TO"):
            parse_remaps(text)
    with pytest.raises(ValueError, match="remap entry '/a:=/y' remaps /a a second time"):
        parse_remaps("/a:=/x,/a:=/y")
    info = {n: BagTopic(n, "std_msgs/msg/String", 1) for n in ("/a", "/b", "/c")}
    assert select_topics(info, [], {}) == {"/a": "/a", "/b": "/b", "/c": "/c"}
    assert select_topics(info, ["/a", "/c"], {"/c": "/z"}) == {"/a": "/a", "/c": "/z"}
    with pytest.raises(ValueError, match=r"topics entry '/d' is not a topic of the bag \(it has \['/a', '/b', '/c'\]"):
        select_topics(info, ["/d"], {})
    with pytest.raises(ValueError, match="remap entry '/d:=/x': /d is not a topic"):
        select_topics(info, [], {"/d": "/x"})
    with pytest.raises(ValueError, match="/a and /b would both be published on /b"):
        select_topics(info, [], {"/a": "/b"})


# --- mot2bag --compressed ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("codec", ["jpeg", "png"])
def test_mot2bag_compressed_round_trip(synth_sequence, tmp_path, codec):
    import cv2

    bag = mot2bag(synth_sequence, tmp_path / "bag", BagOptions(max_frames=3, compressed=codec, jpeg_quality=90))
    topic = IMAGE_TOPIC + "/compressed"
    assert topic == "/camera/image_raw/compressed" and bag_topics(bag)[topic] == "sensor_msgs/msg/CompressedImage"
    assert IMAGE_TOPIC not in bag_topics(bag)
    store, sequence = typestore(), MotSequence(synth_sequence)
    messages = list(read_bag(bag, [topic]))
    assert [m.timestamp_ns for m in messages] == [frame_stamp_ns(k, 25.0, 1.0) for k in range(1, 4)]
    for k, message in enumerate(messages, start=1):
        msg = store.deserialize_cdr(message.data, message.msgtype)
        assert msg.format == f"bgr8; {codec} compressed bgr8" and msg.header.frame_id == "camera"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == message.timestamp_ns
        decoded, frame = cv2.imdecode(np.asarray(msg.data), cv2.IMREAD_COLOR), sequence.read_frame(k)
        if codec == "png":
            np.testing.assert_array_equal(decoded, frame)
        else:  # jpeg at quality 90 of a jpeg frame: close, not equal
            error = np.abs(decoded.astype(int) - frame.astype(int))
            assert decoded.shape == frame.shape and error.mean() < 3.0 and 0 < msg.data.size < frame.size / 4


def test_jpeg_quality_changes_the_size(synth_sequence, tmp_path):
    sizes = []
    for quality in (50, 95):
        bag = mot2bag(synth_sequence, tmp_path / f"q{quality}", BagOptions(max_frames=1, compressed="jpeg",
                                                                           jpeg_quality=quality, include_images=True))
        sizes.append(len(next(read_bag(bag, [IMAGE_TOPIC + "/compressed"])).data))
    assert sizes[0] < sizes[1]


@pytest.mark.parametrize("options, field", [(dict(compressed="gif"), "compressed"), (dict(compressed=""), "compressed"),
                                            (dict(jpeg_quality=0), "jpeg_quality"),
                                            (dict(jpeg_quality=101), "jpeg_quality"),
                                            (dict(jpeg_quality=9.5), "jpeg_quality")])
def test_compressed_options_are_validated_naming_the_field(options, field):
    with pytest.raises(ValueError, match=f"BagOptions.{field}"):
        BagOptions(**options)


def test_cli_mot2bag_compressed(synth_sequence, tmp_path, capsys):
    from cnn_fct_tracker.cli import main

    assert main(["mot2bag", str(synth_sequence), str(tmp_path / "bag"), "--max-frames", "2", "--compressed"]) == 0
    (message, _) = read_bag(tmp_path / "bag", [IMAGE_TOPIC + "/compressed"])
    assert typestore().deserialize_cdr(message.data, message.msgtype).format == "bgr8; jpeg compressed bgr8"
    assert main(["mot2bag", str(synth_sequence), str(tmp_path / "b2"), "--compressed", "png", "--jpeg-quality",
                 "0"]) == 2
    assert "BagOptions.jpeg_quality must be an integer in 1..100, got 0" in capsys.readouterr().err
    assert not (tmp_path / "b2").exists()


def test_start_gate_waits_for_a_settled_graph_or_the_timeout():
    from cnn_fct_tracker.bags import StartGate, parse_wait_for

    gate = StartGate(settle_s=1.5, now_s=100.0)
    assert not gate.open(False, 100.0) and not gate.open(True, 101.0)  # ready since 101
    assert not gate.open(False, 102.0) and not gate.open(True, 103.0)  # not ready in between: settles again
    assert not gate.open(True, 104.4) and gate.open(True, 104.5) and not gate.timed_out
    late = StartGate(settle_s=1.5, now_s=0.0, timeout_s=30.0)
    assert not late.open(False, 29.9) and late.open(False, 30.0) and late.timed_out
    assert parse_wait_for(" /a=1, /b/c=12 ,") == {"/a": 1, "/b/c": 12}
    for bad in ("/a", "/a=x", "=3", "/a=-1"):
        with pytest.raises(ValueError, match=f"wait_for entry {bad!r} is not TOPIC=N"):
            parse_wait_for(bad)


@pytest.mark.parametrize("field, value, named", [
    ("image_topic", "bad topic!", "BagOptions.image_topic"), ("image_topic", "camera/image", "BagOptions.image_topic"),
    ("image_topic", "/camera//image", "BagOptions.image_topic"), ("image_topic", "/camera/1image", "image_topic"),
    ("image_topic", "/camera/", "image_topic"), ("frame_id", "my camera", "BagOptions.frame_id"),
    ("frame_id", "", "BagOptions.frame_id")])
def test_names_ros_would_refuse_are_refused_naming_the_option(field, value, named):
    with pytest.raises(ValueError, match=named):
        BagOptions(**{field: value})
    assert BagOptions(image_topic="/cam0/image_raw", frame_id="cam0_optical_frame").image_topic == "/cam0/image_raw"
