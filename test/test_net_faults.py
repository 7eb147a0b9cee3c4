# SPDX-License-Identifier: Apache-2.0
"""Network faults between the hosts of a graph run (issue 14 §3): what is injected when, and that the graph recovers."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from cnn_fct_lab import net_faults
from cnn_fct_lab.hosts import namespaces_unavailable
from cnn_fct_lab.impair_switch import Impairment
from cnn_fct_lab.net_faults import FAULTS, Injector, NetFault, markdown, switch_markdown, switch_summary


class FakeNetwork:
    """Records what the injector asks of the network."""

    def __init__(self) -> None:
        self.config = SimpleNamespace(names=("camera", "compute"))
        self.calls: list[tuple] = []

    def netem(self, host, arguments):
        self.calls.append(("netem", host, tuple(arguments)))

    def set_link(self, host, up):
        self.calls.append(("up" if up else "down", host))

    def impair(self, impairment):
        self.calls.append(("impair", impairment))


def test_netem_goes_on_every_link_once_the_network_is_up_and_never_again():
    network, injector = FakeNetwork(), Injector(NetFault("loss", netem=("loss", "5%")), frames=30)
    injector(network, None)
    for answered in range(31):
        injector(network, answered)
    assert network.calls == [("netem", "camera", ("loss", "5%")), ("netem", "compute", ("loss", "5%"))]


def test_the_link_goes_down_a_third_of_the_way_in_and_comes_back_after_its_seconds():
    network = FakeNetwork()
    injector = Injector(NetFault("down", down_host="camera", down_seconds=0.3), frames=30)
    injector(network, None)
    injector(network, 9)
    assert network.calls == []  # 9 < 30 / 3
    injector(network, 10)
    assert network.calls == [("down", "camera")] and injector.down_ns and not injector.up_ns
    injector(network, 10)
    assert network.calls == [("down", "camera")]  # not yet 0.3 s
    time.sleep(0.35)
    injector(network, 10)
    injector(network, 30)
    assert network.calls == [("down", "camera"), ("up", "camera")]
    assert (injector.up_ns - injector.down_ns) / 1e9 >= 0.3


def test_through_the_switch_the_impairment_goes_in_once_in_place_of_netem():
    impairment = Impairment(loss=0.05)
    network = FakeNetwork()
    injector = Injector(NetFault("loss", netem=("loss", "5%"), impairment=impairment), frames=30, through_switch=True)
    injector(network, None)
    for answered in range(31):
        injector(network, answered)
    assert network.calls == [("impair", impairment)] and injector.network is network


def test_loss_and_delay_take_the_switch_only_where_netem_is_missing_and_the_switch_baseline_always():
    by_name = {fault.name: fault for fault in FAULTS}
    assert [f.through_switch(netem_missing=True) for f in FAULTS] == [False, True, True, True, False]
    assert [f.through_switch(netem_missing=False) for f in FAULTS] == [False, True, False, False, False]
    assert by_name["5 % packet loss"].impairment.loss == 0.05
    delay = by_name["50 ms delay, 10 ms jitter"].impairment
    assert (delay.delay_s, delay.jitter_s, delay.jitter) == (0.05, 0.01, "normal")


def test_the_switch_table_sums_the_directions_and_says_its_cpu_share():
    counts = {"directions": {"p0->p1": dict(forwarded=90, dropped=10, delayed=0, bytes=9_000_000, send_errors=0),
                             "p1->p0": dict(forwarded=20, dropped=0, delayed=0, bytes=2000, send_errors=1)},
              "ports": {"p0": dict(kernel_dropped=2), "p1": dict(kernel_dropped=0)}, "cpu_s": 3.0, "wall_s": 12.0,
              "exit_code": 0, "held_at_stop": 3}
    summary = switch_summary(counts)
    assert (summary["forwarded"], summary["dropped"], summary["kernel_dropped"], summary["send_errors"]) == \
        (110, 10, 2, 1)
    assert summary["held_at_stop"] == 3
    lines = switch_markdown([{"fault": "none"}, {"fault": "loss", "switch": summary}]).splitlines()
    assert len(lines) == 3 and lines[2] == "| loss | 110 | 10 (8.3) | 0 | 2 | 1 | 90 (9.0), 10 | 3.0 / 12.0 (25) |"
    assert switch_markdown([{"fault": "none"}]) == ""


@pytest.mark.skipif(bool(namespaces_unavailable()), reason="the namespaces are checked first")
def test_a_socket_size_out_of_range_is_refused_naming_the_option(tmp_path, capsys):
    assert net_faults.main(["--out-dir", str(tmp_path / "out"), "--dds-socket-bytes", "-1"]) == 2
    assert "--dds-socket-bytes must be in [0, 2**30], got -1" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    for option, value in (("--frames", "0"), ("--fps", "-1")):  # refused before the folder is claimed
        assert net_faults.main(["--out-dir", str(tmp_path / "out"), option, value]) == 2
        assert f"{option} {value}" in capsys.readouterr().err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("fields, name", [(dict(name=""), "NetFault.name"),
                                          (dict(name="x", impairment=0.05), "NetFault.impairment"),
                                          (dict(name="x", down_host="camera"), "NetFault.down_seconds"),
                                          (dict(name="x", down_after=1.0), "NetFault.down_after")])
def test_a_fault_is_checked_naming_the_field(fields, name):
    with pytest.raises(ValueError, match=name):
        NetFault(**fields)


def test_the_report_counts_against_the_fault_free_run_and_says_what_was_not_run():
    rows = [{"fault": "none", "error": "", "exit_codes": {"a": 0}, "sent": 10, "images_reached_tracker": 9,
             "images_lost": 1, "answered": 10, "frames_lost": 0, "latency_ms_p50": 20.4, "latency_ms_p95": 61.0,
             "idsw": 3, "result_equals_fault_free": True},
            {"fault": "loss", "error": "tc netem is refused by this kernel", "skipped": True},
            {"fault": "down", "error": "", "exit_codes": {"a": 0}, "sent": 10, "images_reached_tracker": 5,
             "images_lost": 5, "answered": 10, "frames_lost": 0, "latency_ms_p50": 300.0, "latency_ms_p95": 2000.0,
             "down_s": 2.0, "recovery_s": 0.4, "idsw": 5, "result_equals_fault_free": False}]
    lines = markdown(rows).splitlines()
    assert lines[2] == "| none | 10 | 9 (1) | 10 (0) | 20 / 61 |  |  | +0 | yes | all 0 |"
    assert lines[3].startswith("| loss | not run: tc netem is refused by this kernel |")
    assert lines[4] == "| down | 10 | 5 (5) | 10 (0) | 300 / 2000 | 2.0 | 0.4 | +2 | no | all 0 |"


@pytest.mark.slow
@pytest.mark.skipif(bool(namespaces_unavailable()), reason=f"network namespaces unavailable: "
                    f"{namespaces_unavailable()}")
def test_the_graph_rides_out_the_camera_link_down_for_a_second_and_answers_every_frame(tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("rosbags")
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.mot import MotSequence, format_results
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig
    from cnn_fct_tracker.core.runtime.pipeline import track_sequence

    frames = 100  # 4 s at 25 FPS: down for 1 s once a fifth is answered (answers lag on a loaded machine)
    sequence = generate(SynthConfig(name="NETF", num_frames=frames, num_walkers=3, seed=2, width=320, height=240),
                        tmp_path)
    bag = mot2bag(sequence, tmp_path / "bag", BagOptions(start_time=1.0))
    fault = NetFault("down 1 s", down_host="camera", down_seconds=1.0, down_after=0.2)
    row = net_faults.run_fault(fault, bag, sequence, tmp_path / "run", 25.0, frames)
    assert row["error"] == "" and row["exit_codes"] and not any(row["exit_codes"].values()), row
    assert row["answered"] == row["sent"] == frames and row["frames_lost"] == 0
    # Mid-stream: frames were published after the link came back, and answered (recovery_s is not None).
    assert row["down_s"] >= 1.0 and row["recovery_s"] is not None, row
    # The frames sent while the link was down waited for it (reliable detections, queued, then repaired) ...
    assert row["latency_ms_p95"] >= 500, row
    # ... and the tracks are the offline run's: nothing lost, no identity changed.
    offline = track_sequence(MotSequence(sequence), detector_config=DetectorConfig(backend="regions"))
    assert (tmp_path / "run" / "tracks.txt").read_text() == format_results(offline.rows)
    assert Path(tmp_path / "run" / "tracker.json").is_file()


@pytest.mark.slow
@pytest.mark.skipif(bool(namespaces_unavailable()), reason=f"network namespaces unavailable: "
                    f"{namespaces_unavailable()}")
def test_through_the_lossy_delaying_userspace_switch_the_graph_answers_every_frame_and_exits_0(tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("rosbags")
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    frames = 50
    sequence = generate(SynthConfig(name="NETS", num_frames=frames, num_walkers=3, seed=2, width=320, height=240),
                        tmp_path)
    bag = mot2bag(sequence, tmp_path / "bag", BagOptions(start_time=1.0))
    fault = NetFault("loss and delay", impairment=Impairment(loss=0.05, delay_s=0.02, jitter_s=0.005, seed=4))
    row = net_faults.run_fault(fault, bag, sequence, tmp_path / "run", 25.0, frames, through_switch=True)
    assert row["error"] == "" and row["exit_codes"] and not any(row["exit_codes"].values()), row
    # Reliable detections are repaired, so every frame is answered; some best-effort images may be lost.
    assert row["answered"] == row["sent"] == frames and row["frames_lost"] == 0, row
    switch = row["switch"]
    assert switch["exit_code"] == 0 and switch["dropped"] > 0  # every frame kept was held, then sent (or not yet)
    assert switch["delayed"] == switch["forwarded"] + switch["send_errors"] + switch["held_at_stop"], switch
    assert 0.02 < switch["dropped"] / (switch["dropped"] + switch["forwarded"]) < 0.1, switch
    # At the jumbo MTU a 230,400-byte image is a few frames, not 160: the images crossed the switch.
    assert switch["camera_to_compute"]["bytes"] >= row["images_reached_tracker"] * 320 * 240 * 3, switch
    assert row["latency_ms_p50"] >= 20, row  # the image's frames were held 20 ± 5 ms on their way to the tracker
