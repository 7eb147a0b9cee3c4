# SPDX-License-Identifier: Apache-2.0
"""The re-ID peers of ``tools/benchmarks/run_peers.py`` and how ``cnn-fct-lab bench`` asks for them (no peer is run)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cnn_fct_lab import benchmark

RUN_PEERS = Path(__file__).resolve().parent.parent / "tools" / "benchmarks" / "run_peers.py"


@pytest.fixture(scope="module")
def run_peers():
    """Import ``tools/benchmarks/run_peers.py`` as a module (it is a script, not part of the package)."""
    spec = importlib.util.spec_from_file_location("run_peers_under_test", RUN_PEERS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reid_peers_are_not_in_the_default_set(run_peers):
    assert set(run_peers.REID_PEERS).isdisjoint(run_peers.PEERS)
    assert run_peers.REID_PEERS == ("boxmot_botsort", "boxmot_hybridsort", "boxmot_deepocsort",
                                    "boxmot_strongsort", "boxmot_boosttrack")


def test_reid_peer_without_weights_names_the_option(run_peers, tmp_path):
    with pytest.raises(ValueError, match="--reid-weights"):
        run_peers.make_peer("boxmot_botsort", 7.0)
    with pytest.raises(FileNotFoundError, match="not found"):
        run_peers.make_peer("boxmot_strongsort", 7.0, tmp_path / "missing.onnx")
    with pytest.raises(ValueError, match="boxmot_boosttrack"):
        run_peers.make_peer("nope", 7.0)


def test_a_failing_peer_is_reported_not_fatal(tmp_path):
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    root = generate(SynthConfig(name="PEERS", num_frames=3, num_walkers=2), tmp_path / "data")
    completed = subprocess.run([sys.executable, str(RUN_PEERS), str(root), str(tmp_path / "out"),
                                "--peers", "boxmot_deepocsort"], capture_output=True, text=True, check=True)
    answer = json.loads(completed.stdout.strip().splitlines()[-1])
    assert answer["median_ms_per_frame"] == {}
    assert "--reid-weights" in answer["errors"]["boxmot_deepocsort"]
    assert not (tmp_path / "out" / "boxmot_deepocsort").exists()


def test_bench_passes_the_reid_network_and_collects_errors(monkeypatch, tmp_path):
    seen = {}

    def fake_run(command, **kwargs):
        seen["command"] = command
        answer = {"sequence": "S", "median_ms_per_frame": {"boxmot_botsort": 90.0},
                  "errors": {"boxmot_strongsort": "RuntimeError: boom"}}
        return subprocess.CompletedProcess(command, 0, stdout=json.dumps(answer) + "\n", stderr="")

    monkeypatch.setattr(benchmark.subprocess, "run", fake_run)
    errors: dict[str, str] = {}
    timings = benchmark.run_peers(Path("py"), tmp_path, tmp_path / "out", tmp_path / "det.txt", None,
                                  tmp_path / "osnet.onnx", errors)
    assert timings == {"boxmot_botsort": 90.0}
    assert errors == {"boxmot_strongsort": "RuntimeError: boom"}
    assert seen["command"][-2:] == ["--reid-weights", str(tmp_path / "osnet.onnx")]
    benchmark.run_peers(Path("py"), tmp_path, tmp_path / "out", tmp_path / "det.txt", 5)
    assert "--reid-weights" not in seen["command"] and seen["command"][-2:] == ["--max-frames", "5"]
    assert "boxmot_strongsort: RuntimeError: boom" in benchmark._failures(errors)
    assert benchmark._failures({}) == ""
