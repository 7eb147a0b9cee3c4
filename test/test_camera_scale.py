# SPDX-License-Identifier: Apache-2.0
"""``tools/benchmarks/camera_scale.py`` on fake results: per-camera numbers, table, saturation, plot and report section.

No graph is run (no DDS): the measurement itself is ``cnn-fct graph --cameras K``, tested in test_cameras.py.
"""

from __future__ import annotations

import json
import runpy
from pathlib import Path
from types import SimpleNamespace
from xml.etree import ElementTree

import pytest

CAMERA_SCALE = Path(__file__).resolve().parent.parent / "tools" / "benchmarks" / "camera_scale.py"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
S = 1_000_000_000  # ns per second


@pytest.fixture(scope="module")
def cs():
    """``tools/benchmarks/camera_scale.py``'s functions (it is a script, not part of the package)."""
    return SimpleNamespace(**runpy.run_path(str(CAMERA_SCALE), run_name="camera_scale_under_test"))


def camera(name: str, answered: int, rate: float, p50: float, p95: float, expected: int = 100,
           first: int = 0) -> dict:
    """One camera of a fake run: ``answered`` frames over ``answered / rate`` seconds from ``first``."""
    return {"camera": name, "expected": expected, "published": expected, "answered": answered,
            "dropped": expected - answered, "answered_per_s": rate, "first_published_ns": first,
            "last_answered_ns": first + round(answered / rate * S), "latency_ms_p50": p50,
            "latency_ms_p95": p95, "tracker_ms_p50": 9.0}


def run(cams: list[dict], hosts: list[str] | None = None) -> dict:
    return {"cameras": len(cams), "hosts": hosts or [], "fps": 25.0, "frames": 100, "run_seconds": 30.0,
            "graph_cpu_seconds": 41.0, "error": "", "load_average_1min_before": 2.0,
            "load_average_1min_after": 3.5, "per_camera": cams}


def fake_runs() -> list[dict]:
    """K = 1 keeps pace; K = 2 on one host: one camera at 20 frames/s; K = 2 on 3 hosts: 10 frames lost."""
    return [run([camera("cam0", 100, 25.0, 40.0, 60.0)]),
            run([camera("cam0", 100, 25.0, 90.0, 300.0), camera("cam1", 100, 20.0, 120.0, 700.0)]),
            run([camera("cam0", 90, 18.0, 800.0, 1200.0), camera("cam1", 100, 20.0, 700.0, 1100.0)],
                hosts=["camera", "compute", "consumer"])]


def test_camera_result_from_the_player_log_and_tracker_report(cs, tmp_path):
    published, report = tmp_path / "published.json", tmp_path / "tracker.json"
    # 4 images at 25 FPS from t = 10 s; 3 answered, 50, 60 and 110 ms after their image.
    stamps = [1000, 1040, 1080, 1120]
    walls = [10 * S + i * 40_000_000 for i in range(4)]
    published.write_text(json.dumps({"/camera/image_raw": {str(s): w for s, w in zip(stamps, walls)}}))
    answers = [[1000, walls[0] + 50_000_000, 4.0], [1040, walls[1] + 60_000_000, 6.0],
               [1080, walls[2] + 110_000_000, 8.0]]
    report.write_text(json.dumps({"frames": answers, "counters": {}}))
    row = cs.camera_result(published, report, "cam3", expected=5)
    assert (row["published"], row["answered"], row["dropped"]) == (4, 3, 2)
    # Span: first image at 10.000 s, last tracks at 10.080 + 0.110 = 10.190 s -> 3 / 0.19 s.
    assert row["answered_per_s"] == pytest.approx(round(3 / 0.19, 2))
    assert row["latency_ms_p50"] == pytest.approx(60.0)
    assert row["latency_ms_p95"] == pytest.approx(60.0 + 0.9 * 50.0)  # numpy's linear percentile of 50, 60, 110
    assert row["tracker_ms_p50"] == pytest.approx(6.0)


def test_a_camera_whose_files_are_missing_answered_nothing(cs, tmp_path):
    row = cs.camera_result(tmp_path / "none.json", tmp_path / "none2.json", "cam7", expected=100)
    assert (row["answered"], row["dropped"], row["answered_per_s"], row["latency_ms_p95"]) == (0, 100, 0.0, None)
    s = cs.summary(run([camera("cam0", 100, 25.0, 40.0, 60.0), row]))
    assert (s["answered"], s["dropped"], s["per_camera_min"], s["latency_ms_p95"]) == (100, 100, 0.0, 60.0)
    assert "| - / - | - |" in cs.markdown([run([row])])


def test_summary_and_table_take_the_slowest_mean_total_and_worst_camera(cs):
    one_host_2 = fake_runs()[1]
    s = cs.summary(one_host_2)
    assert (s["per_camera_min"], s["per_camera_mean"], s["total_per_s"]) == (20.0, 22.5, 45.0)
    assert (s["latency_ms_p50"], s["latency_ms_p95"], s["dropped"]) == (120.0, 700.0, 0)
    table = cs.markdown(fake_runs()).splitlines()
    assert table[3] == ("| one host (loopback) | 2 | 200 / 200 | 20.0 / 22.5 / 45.0 | 0 | 120 / 700 | 9.0 | 2 / 0.0 | "
                        "41 / 30 | 2.0 / 3.5 |")
    assert table[4].startswith("| 3 hosts | 2 | 190 / 200 | 18.0 / 19.0 / ")
    assert "| 10 | 800 / 1200 |" in table[4]


def test_cameras_that_started_late_are_counted_at_once_only_where_they_overlap(cs):
    assert cs.most_at_once([(0, 4 * S), (2 * S, 6 * S), (10 * S, 12 * S), (11 * S, 12 * S)]) == 2
    assert cs.most_at_once([(0, 2 * S), (2 * S, 3 * S)]) == 1  # one ends as the next starts
    assert cs.most_at_once([(0, 9 * S), (1 * S, 8 * S), (2 * S, 3 * S)]) == 3
    late = run([camera("cam0", 100, 25.0, 40.0, 60.0), camera("cam1", 100, 20.0, 40.0, 60.0, first=20 * S)])
    s = cs.summary(late)
    # cam0 answered over 0..4 s, cam1 over 20..25 s: each at its own rate, never both at once.
    assert (s["total_per_s"], s["at_once"], s["start_spread_s"]) == (45.0, 1, pytest.approx(20.0))
    assert "| 20.0 / 22.5 / 45.0 | 0 | 40 / 60 | 9.0 | 1 / 20.0 | 41 / 30 |" in cs.markdown([late])


def test_saturation_names_the_last_k_that_keeps_pace_and_the_first_that_does_not(cs):
    assert cs.saturation(fake_runs()) == {"one host (loopback)": (1, 2), "3 hosts": (None, 2)}
    sentence = cs.saturation_sentence(fake_runs())
    assert ("one host (loopback): every camera keeps pace up to K = 1; at K = 2 the slowest camera is answered "
            "at 20.0 frames/s (45.0 in total), p95 latency 700 ms, 0 of 200 frames not answered.") in sentence
    assert "3 hosts: at K = 2 the slowest camera is answered at 18.0 frames/s" in sentence
    assert "10 of 200 frames not answered" in sentence
    assert cs.saturation(fake_runs()[:1]) == {"one host (loopback)": (1, None)}


def test_notes_name_a_run_not_all_at_once_and_each_camera_that_lost_frames(cs):
    late = run([camera("cam0", 100, 25.0, 40.0, 60.0), camera("cam1", 100, 25.0, 40.0, 60.0, first=20 * S),
                camera("cam2", 100, 25.0, 40.0, 60.0, first=S)])
    assert cs.notes([late]) == ("K = 3 (one host (loopback)): at most 2 of the 3 cameras were being answered at "
                                "the same time (start spread 20 s), so its total adds rates measured 2 at a time "
                                "or fewer.")
    lossy = run([camera("cam0", 5, 25.0, 1.0, 2.0), camera("cam1", 100, 25.0, 1.0, 2.0),
                 camera("cam2", 48, 25.0, 1.0, 2.0)], hosts=["a", "b"])
    assert cs.notes([lossy]) == ("K = 3 (2 hosts): frames answered by the cameras that lost some: cam0 5 of 100, "
                                 "cam2 48 of 100.")
    assert cs.notes(fake_runs()) == "K = 2 (3 hosts): frames answered by the cameras that lost some: cam0 90 of 100."


def test_merge_replaces_a_run_of_the_same_hosts_and_k(cs):
    saved = fake_runs()
    again = run([camera("cam0", 100, 24.0, 41.0, 61.0)])
    merged = cs.merge(saved, [again, run([camera(f"cam{k}", 100, 10.0, 1.0, 2.0) for k in range(8)])])
    assert [(cs.where(r), r["cameras"]) for r in merged] == [("one host (loopback)", 1), ("one host (loopback)", 2),
                                                             ("one host (loopback)", 8), ("3 hosts", 2)]
    assert merged[0] is again


def test_a_raised_discovery_range_is_its_own_row(cs, tmp_path):
    raised = run([camera(f"cam{k}", 90, 10.0, 1.0, 2.0) for k in range(8)])
    raised["discovery_peers"] = 64
    default = run([camera(f"cam{k}", 100, 10.0, 1.0, 2.0) for k in range(8)])
    merged = cs.merge(fake_runs(), [raised, default])
    assert [(cs.where(r), r["cameras"]) for r in merged] == [
        ("one host (loopback)", 1), ("one host (loopback)", 2), ("one host (loopback)", 8),
        ("one host (loopback), 64 discovery peers", 8), ("3 hosts", 2)]
    assert "| one host (loopback), 64 discovery peers | 8 | 720 / 800 |" in cs.markdown(merged)
    from cnn_fct_tracker.graph import loopback_peers_profile

    profile = ElementTree.parse(loopback_peers_profile(tmp_path / "p.xml", 64)).getroot()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    descriptors = profile.findall("f:transport_descriptors/f:transport_descriptor", ns)
    transports = {t.find("f:type", ns).text: t for t in descriptors}
    assert set(transports) == {"UDPv4", "SHM"}  # loopback UDP for discovery, shared memory for the images
    udp = transports["UDPv4"]
    assert udp.find("f:maxInitialPeersRange", ns).text == "64"
    assert [a.text for a in udp.findall("f:interfaceWhiteList/f:address", ns)] == ["127.0.0.1"]
    participant = profile.find("f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert [t.text for t in participant.findall("f:rtps/f:userTransports/f:transport_id", ns)] == [
        transports[kind].find("f:transport_id", ns).text for kind in ("SHM", "UDPv4")]


def test_outputs_the_plot_and_a_report_section_replaced_on_every_run(cs, tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    report = docs / "report.md"
    report.write_text("# Report\n\nEarlier sections.\n")
    saved = {"machine": {"cpus": 2, "cpu": "Fake CPU", "platform": "Linux"}, "commands": ["camera_scale.py --x"],
             "runs": fake_runs()}
    results, plot_path = docs / "scale.json", docs / "plot_camera_scale.png"
    cs.write_outputs(saved, results, report, plot_path)
    assert plot_path.read_bytes().startswith(PNG_SIGNATURE)
    assert json.loads(results.read_text()) == saved
    first = report.read_text()
    assert first.startswith("# Report\n\nEarlier sections.\n\n" + cs.SECTION_START)
    assert "![K cameras at once" in first and "(plot_camera_scale.png)" in first
    assert "camera_scale.py --x" in first and "Machine: 2 cores\n(Fake CPU), Linux" in first
    assert cs.markdown(fake_runs()) in first
    report.write_text(first + "\nA section after it.\n")
    saved["runs"] = fake_runs()[:1]
    cs.write_outputs(saved, results, report, plot_path)
    second = report.read_text()
    assert second.count(cs.SECTION_START) == 1 and second.count(cs.SECTION_END) == 1
    assert second.endswith(cs.SECTION_END + "\n\nA section after it.\n")
    assert "| 3 hosts |" not in second and "up to K = 1, the largest K measured" in second


def test_redraw_through_main_and_bad_input_exits_2(cs, tmp_path, capsys):
    results, report, plot_path = tmp_path / "r.json", tmp_path / "r.md", tmp_path / "p.png"
    results.write_text(json.dumps({"machine": {}, "commands": [], "runs": fake_runs()}))
    paths = ["--results", str(results), "--report", str(report), "--plot", str(plot_path)]
    assert cs.main(["--redraw", *paths]) == 0
    assert cs.SECTION_START in report.read_text() and plot_path.read_bytes().startswith(PNG_SIGNATURE)
    capsys.readouterr()
    assert cs.main(["--cameras", "1,x", *paths]) == 2
    assert "--cameras must be a comma list of integers, got '1,x'" in capsys.readouterr().err
    assert cs.main(["--cameras", "0", *paths]) == 2
    assert "--cameras must be in 1..16" in capsys.readouterr().err
    assert cs.main(["--frames", "0", *paths]) == 2
    assert "--frames must be at least 1" in capsys.readouterr().err
    assert cs.main(["--discovery-peers", "64", "--hosts", "a,b", *paths]) == 2
    assert "--discovery-peers must be in 33..1000 and without --hosts" in capsys.readouterr().err
    assert cs.main(["--discovery-peers", "8", *paths]) == 2
    assert "got 8" in capsys.readouterr().err
    results.write_text("{not json")
    assert cs.main(["--redraw", *paths]) == 2
    assert f"--results {results}: not JSON" in capsys.readouterr().err
    results.write_text("[]")
    assert cs.main(["--redraw", *paths]) == 2
    assert "not a camera_scale results file" in capsys.readouterr().err
