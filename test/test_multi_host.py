# SPDX-License-Identifier: Apache-2.0
"""The live graph across hosts: network namespaces on this machine, joined by a bridge that exists only inside them.

Skipped, with the reason, where namespaces cannot be made (no CAP_NET_ADMIN, no ``ip``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_lab import hosts as hosts_module  # noqa: E402
from cnn_fct_lab.cli import main as lab_main  # noqa: E402
from cnn_fct_lab.hosts import (  # noqa: E402,E501
    HostDeployment,
    HostNetwork,
    HostsConfig,
    HostsError,
    place_nodes,
    remove_stale,
)

from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.graph import GraphConfig, GraphError, run_graph  # noqa: E402
from test.conftest import REPO, private_domain_environment  # noqa: E402

UNAVAILABLE = hosts_module.namespaces_unavailable()
needs_namespaces = pytest.mark.skipif(bool(UNAVAILABLE), reason=f"network namespaces unavailable: {UNAVAILABLE}")

FRAMES, WIDTH, HEIGHT = 20, 320, 240


def _own_namespaces() -> list[str]:
    """Return the namespaces this process made (named ``cfh-<pid>-...``)."""
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in listed.splitlines() if line.startswith(f"cfh-{os.getpid()}-")]


def _root_links() -> list[str]:
    listed = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True).stdout
    return sorted(line.split(":")[1].strip() for line in listed.splitlines())


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """Return a 20-frame 320x240 bag of a synthetic scene (images, detections, ground truth)."""
    folder = tmp_path_factory.mktemp("hosts_bag")
    root = generate(SynthConfig(name="MH", num_frames=FRAMES, num_walkers=2, seed=4, width=WIDTH, height=HEIGHT),
                    folder)
    return mot2bag(root, folder / "bag", BagOptions(start_time=1.0))


@pytest.mark.parametrize("names, expected", [
    (["solo"], {"bag_player": "solo", "segmentation_node": "solo", "detection_node": "solo",
                "tracker_node": "solo", "track_recorder": "solo", "pipeline_process": "solo"}),
    (["a", "b"], {"bag_player": "a", "segmentation_node": "a", "detection_node": "a",
                  "tracker_node": "b", "track_recorder": "b"}),
    (["camera", "compute", "consumer"], {"bag_player": "camera", "segmentation_node": "camera",
                                         "detection_node": "camera", "tracker_node": "compute",
                                         "track_recorder": "consumer"}),
])
def test_nodes_are_placed_by_role_in_the_order_of_the_host_names(names, expected):
    assert place_nodes(names) == expected


@pytest.mark.parametrize("names", [[], ["a", "b", "c", "d"], ["a", "a"]])
def test_a_host_list_that_does_not_fit_the_roles_is_refused_naming_the_option(names):
    with pytest.raises(HostsError, match="--hosts takes 1 to 3 distinct names"):
        place_nodes(names)


@pytest.mark.parametrize("config, field", [
    (dict(names=()), "HostsConfig.names"), (dict(names=("Camera",)), "HostsConfig.names"),
    (dict(names=("a-b",)), "HostsConfig.names"), (dict(names=("a", "a")), "more than once"),
    (dict(names=("a",), subnet="8.8.8"), "HostsConfig.subnet"), (dict(names=("a",), subnet="10.300.0"), "subnet"),
    (dict(names=("a",), userspace_switch=0.05), "HostsConfig.userspace_switch"),
    (dict(names=("a",), mtu=1000), "HostsConfig.mtu"), (dict(names=("a",), mtu=65536), "HostsConfig.mtu"),
])
def test_host_configs_are_checked_naming_the_field(config, field):
    with pytest.raises(ValueError, match=field):
        HostsConfig(**config)


def test_the_links_get_a_jumbo_mtu_with_the_userspace_switch_unless_told_otherwise():
    from cnn_fct_lab.impair_switch import Impairment

    assert HostsConfig(("a",)).link_mtu == 1500
    assert HostsConfig(("a",), userspace_switch=Impairment()).link_mtu == hosts_module.JUMBO_MTU == 65535
    assert HostsConfig(("a",), userspace_switch=Impairment(), mtu=9000).link_mtu == 9000


def test_host_processes_use_udp_only_and_keep_options_given_for_it():
    network = HostNetwork(HostsConfig(("a",)))
    assert network.environment({"FASTDDS_BUILTIN_TRANSPORTS": "SHM"})["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    sized = network.environment({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4?sockets_size=4194304"})
    assert sized["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4?sockets_size=4194304"
    assert sized["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


@pytest.mark.parametrize("placement", [["--processes", "one"], ["--one-process"]])
def test_one_process_across_two_hosts_is_refused_before_any_work(bag, tmp_path, capsys, placement):
    # detection on the camera host, tracking on the compute host: a pipeline_process would have run on neither
    # (the root namespace, where no image comes) before this was refused
    out = tmp_path / "res.txt"
    assert lab_main(["graph", str(bag), "--fps", "25", "--hosts", "camera,compute", "--out", str(out),
                     *placement]) == 2
    error = capsys.readouterr().err
    assert "--hosts camera,compute puts detection and tracking on different hosts" in error
    assert "Traceback" not in error and not out.exists()


def test_the_cli_refuses_bad_host_names_before_any_work(bag, tmp_path, capsys):
    out = tmp_path / "res.txt"
    assert lab_main(["graph", str(bag), "--fps", "25", "--hosts", "camera,Compute", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "'Compute' is not a host name" in error and "Traceback" not in error and not out.exists()


@needs_namespaces
def test_hosts_are_namespaces_on_a_private_bridge_that_leave_nothing_behind():
    before = _root_links()
    network = HostNetwork(HostsConfig(("camera", "compute")))
    with network:
        assert sorted(_own_namespaces()) == sorted([network.switch, network.namespace("camera"),
                                                    network.namespace("compute")])
        shown = subprocess.run([*network.exec_prefix("compute"), "ip", "-br", "addr"], capture_output=True,
                               text=True).stdout
        assert "10.213.0.2/24" in shown and shown.startswith("lo") and "UNKNOWN" in shown.splitlines()[0]
        ping = subprocess.run([*network.exec_prefix("camera"), sys.executable, "-c",
                               "import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); "
                               "s.sendto(b'x' * 1000, ('10.213.0.2', 9))"], capture_output=True, text=True)
        assert ping.returncode == 0, ping.stderr
        counters = network.link_bytes()
        assert counters["camera"].sent >= 1000 and counters["compute"].received >= 1000
        assert _root_links() == before  # nothing of the hosts' network is in the machine's own namespace
    assert _own_namespaces() == [] and _root_links() == before


@needs_namespaces
def test_namespaces_of_a_dead_run_are_removed_and_those_of_a_live_one_kept():
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale, live = f"cfh-{dead.pid}-abcdef-camera", f"cfh-{os.getppid()}-abcdef-camera"
    try:
        for name in (stale, live):
            subprocess.run(["ip", "netns", "add", name], check=True)
        assert stale in remove_stale() and live not in remove_stale()
        listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert stale not in listed and live in listed
    finally:
        for name in (stale, live):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def test_hosts_that_cannot_be_made_are_an_error_with_the_reason(monkeypatch):
    monkeypatch.setattr(hosts_module, "namespaces_unavailable", lambda: "no CAP_NET_ADMIN here")
    with pytest.raises(HostsError, match="cannot make the hosts a, b: no CAP_NET_ADMIN here"):
        HostNetwork(HostsConfig(("a", "b"))).up()


def _config(bag: Path, out: Path, logs: Path) -> GraphConfig:
    return GraphConfig(bag_path=bag, output_path=out, params_file=REPO / "config" / "pipeline.yaml",
                       frame_rate=25.0, start_time=1.0, log_dir=logs)


@pytest.mark.slow
@needs_namespaces
def test_the_graph_across_three_hosts_gives_the_single_host_result_and_its_images_cross_the_links(bag, tmp_path):
    single = run_graph(_config(bag, tmp_path / "single.txt", tmp_path / "logs_single"),
                       private_domain_environment(), timeout=120, drain=15)
    multi = run_graph(_config(bag, tmp_path / "multi.txt", tmp_path / "logs_multi"), private_domain_environment(),
                      timeout=120, drain=15, deployment=HostDeployment(["camera", "compute", "consumer"]))
    assert single.frames == multi.frames == FRAMES
    assert multi.output_path.read_text() == single.output_path.read_text() != ""
    image_bytes = FRAMES * WIDTH * HEIGHT * 3  # bgr8
    links = multi.link_bytes
    # The tracker (compute) pairs every image with its detections: every image crossed the camera's link
    # and the compute host's; the recorder (consumer) gets tracks only.
    assert links["camera"].sent >= image_bytes and links["compute"].received >= image_bytes, links
    assert links["consumer"].received < image_bytes / 4 and links["consumer"].sent > 0, links
    assert single.link_bytes == {} and _own_namespaces() == []


@pytest.mark.slow
@needs_namespaces
def test_a_failed_run_across_hosts_removes_its_namespaces_and_writes_nothing(bag, tmp_path):
    out = tmp_path / "res.txt"
    config = _config(bag, out, tmp_path / "logs")
    config.node_parameters = {"detection_node": {"backend": "onnx", "model_path": str(tmp_path / "missing.onnx")}}
    with pytest.raises(GraphError, match="detection_node exited with code") as error:
        run_graph(config, private_domain_environment(), timeout=120, drain=5,
                  deployment=HostDeployment(["camera", "compute"]))
    assert "missing.onnx" in str(error.value) and f"{out} was not written" in str(error.value)
    assert not out.exists() and _own_namespaces() == []
