# SPDX-License-Identifier: Apache-2.0
"""What real cameras record, through the live graph: a bare .mcap, compressed images, a topic of an unknown type."""

import pytest

pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import BagOptions, mot2bag, read_bag, typestore  # noqa: E402
from cnn_fct_tracker.core.data.mot import MotSequence, format_results  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.core.runtime.pipeline import track_sequence  # noqa: E402
from cnn_fct_tracker.graph import GraphConfig, GraphError, image_input  # noqa: E402
from test.bag_tools import MADE_UP, MADE_UP_TYPE, TF, bare_mcap  # noqa: E402

FRAMES = 30


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return generate(SynthConfig(name="INPUTS", num_frames=FRAMES, seed=4, scenarios=("person_occlusion",)),
                    tmp_path_factory.mktemp("inputs"))


def with_foreign_topics(source, target):
    """Copy a bag adding /tf (a type this Python may lack) and a made-up type, as a robot's recording has."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    messages = list(read_bag(source))
    with Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for message in messages:
            if message.topic not in connections:
                connections[message.topic] = writer.add_connection(message.topic, message.msgtype, typestore=store)
        tf = writer.add_connection(TF, "tf2_msgs/msg/TFMessage", typestore=store)
        made_up = writer.add_connection(MADE_UP, MADE_UP_TYPE, msgdef="int32 x\n", rihs01="RIHS01_" + "0" * 64)
        empty_tf = store.serialize_cdr(store.types["tf2_msgs/msg/TFMessage"](transforms=[]), "tf2_msgs/msg/TFMessage")
        for message in messages:
            writer.write(connections[message.topic], message.timestamp_ns, message.data)
            writer.write(tf, message.timestamp_ns, empty_tf)
            writer.write(made_up, message.timestamp_ns, b"\x00\x01\x00\x00\x07\x00\x00\x00")
    return target


def test_image_input_names_what_the_bag_has(scene, tmp_path):
    raw = mot2bag(scene, tmp_path / "raw", BagOptions(start_time=1.0))
    compressed = mot2bag(scene, tmp_path / "jpeg", BagOptions(start_time=1.0, compressed="jpeg"))
    assert image_input(raw, "/camera/image_raw") == ("raw", "/camera/image_raw")
    assert image_input(compressed, "/camera/image_raw") == ("compressed", "/camera/image_raw/compressed")
    with pytest.raises(GraphError, match=r"0 images to track .*expected /camera/image_raw \(sensor_msgs/msg/Image\);"
                       r" the bag has /camera/image_raw/compressed \(sensor_msgs/msg/CompressedImage"):
        image_input(compressed, "/camera/image_raw", "raw")
    with pytest.raises(GraphError, match=r"/camera/image_raw/compressed is sensor_msgs/msg/CompressedImage"):
        image_input(compressed, "/camera/image_raw/compressed", "raw")  # the compressed topic named as raw
    with pytest.raises(GraphError, match="the bag has /camera/image_raw"):
        image_input(raw, "/front/image", "auto")
    with pytest.raises(ValueError, match="image_transport"):
        GraphConfig(bag_path=raw, output_path=tmp_path / "x.txt", image_transport="theora")


@pytest.mark.slow
def test_bare_mcap_with_compressed_images_and_unknown_types_plays_through_the_graph(scene, tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("vision_msgs.msg")
    from cnn_fct_tracker.graph import run_graph
    from test.conftest import REPO, private_domain_environment

    png = mot2bag(scene, tmp_path / "png", BagOptions(start_time=1.0, compressed="png"))
    bare = bare_mcap(with_foreign_topics(png, tmp_path / "robot"))
    assert bare.suffix == ".mcap" and not (bare.parent / "metadata.yaml").exists()
    result = tmp_path / "live.txt"
    config = GraphConfig(bag_path=bare, output_path=result, params_file=REPO / "config" / "pipeline.yaml",
                         frame_rate=25.0, start_time=1.0, log_dir=tmp_path / "logs")
    run = run_graph(config, private_domain_environment(), timeout=300)
    assert run.frames == FRAMES
    # png is lossless: the same pixels as the offline run, so the same tracks, frame for frame.
    offline = track_sequence(MotSequence(scene), detector_config=DetectorConfig(backend="regions"))
    assert result.read_text() == format_results(offline.rows)
    player = (tmp_path / "logs" / "bag_player.log").read_text()
    import importlib.util

    # /tf is skipped only where tf2_msgs is missing (build_interfaces.sh builds it into the venv).
    has_tf2_msgs = importlib.util.find_spec("tf2_msgs") is not None
    assert (f"skipping topic {TF}" in player) != has_tf2_msgs and f"skipping topic {MADE_UP}" in player, player[-2000:]


def test_segmentation_runs_only_for_the_backend_that_uses_it(scene, tmp_path):
    # The backend may come from the params file: the player must not wait for a regions subscriber no node makes.
    from cnn_fct_tracker.graph import graph_commands

    raw = mot2bag(scene, tmp_path / "raw", BagOptions(start_time=1.0))
    params = tmp_path / "onnx.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    backend: onnx\n    model_path: m.onnx\n")
    onnx = graph_commands(GraphConfig(bag_path=raw, output_path=tmp_path / "r.txt", params_file=params))
    assert "segmentation_node" not in onnx
    wait_for = next(a for a in onnx["bag_player"] if a.startswith("wait_for:="))
    assert "regions" not in wait_for and "/detection_node/detections=1" in wait_for
    regions = graph_commands(GraphConfig(bag_path=raw, output_path=tmp_path / "r.txt", params_file=params,
                                         node_parameters={"detection_node": {"backend": "regions"}}))
    assert "segmentation_node" in regions
    assert "/segmentation_node/regions=1" in next(a for a in regions["bag_player"] if a.startswith("wait_for:="))


def test_many_processes_on_one_machine_get_a_loopback_profile_with_room_for_all(tmp_path):
    # rmw_fastrtps announces a participant to 32 local ones only: 8 cameras (40 processes) would not all meet.
    from cnn_fct_tracker.graph import LOCALHOST_PEERS, many_process_environment

    assert many_process_environment({"A": "1"}, 5 * 2, tmp_path) == {"A": "1"}  # two cameras: the defaults
    env = many_process_environment({"A": "1"}, 5 * 8, tmp_path)
    profile = (tmp_path / "fastdds_loopback_peers.xml").read_text()
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "fastdds_loopback_peers.xml") and env["A"] == "1"
    assert "<maxInitialPeersRange>48</maxInitialPeersRange>" in profile and 48 > LOCALHOST_PEERS
    assert "<address>127.0.0.1</address>" in profile and "<useBuiltinTransports>false" in profile  # loopback only
    mine = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}
    assert many_process_environment(mine, 5 * 8, tmp_path) == mine  # a user's own profile is left alone


def test_with_the_public_backend_the_player_waits_for_one_image_subscriber_not_two(tmp_path):
    # Only the tracker takes the images then: waiting for a second subscriber held every public run 30 s.
    from cnn_fct_tracker.graph_processes import GraphConfig, graph_commands

    bag = tmp_path / "bag"
    bag.mkdir()

    def waited(backend: str) -> str:
        config = GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", frame_rate=25.0,
                             node_parameters={"detection_node": {"backend": backend}})
        command = graph_commands(config)["bag_player"]
        return next(arg.split(":=")[1] for arg in command if arg.startswith("wait_for_subscribers:="))

    assert waited("public") == "1" and waited("onnx") == "2" and waited("regions") == "2"


def test_a_scoring_replay_paces_its_images_on_the_tracks_and_a_live_run_does_not(tmp_path):
    from cnn_fct_tracker.graph_processes import SCORING_MAX_UNANSWERED, GraphConfig, graph_commands

    bag = tmp_path / "bag"
    bag.mkdir()

    def player(**options) -> dict[str, str]:
        command = graph_commands(GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", **options))["bag_player"]
        return dict(arg.split(":=", 1) for arg in command if ":=" in arg)

    scoring = player()
    assert scoring["answer_topic"] == "tracker_node/tracks" and scoring["frame_topic"] == "/camera/image_raw"
    assert scoring["max_unanswered"] == str(SCORING_MAX_UNANSWERED) and SCORING_MAX_UNANSWERED < 30  # pairing cache
    assert player(image_transport="compressed")["frame_topic"] == "/camera/image_raw/compressed"
    assert player(namespace="/cam1")["answer_topic"] == "tracker_node/tracks"  # relative: inside /cam1
    assert "answer_topic" not in player(live=True) and "answer_topic" not in player(max_unanswered=0)
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="GraphConfig.max_unanswered"):
            GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", max_unanswered=bad)
