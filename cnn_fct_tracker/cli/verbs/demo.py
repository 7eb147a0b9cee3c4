# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct demo``: synth -> mot2bag -> the live node graph (separate processes over DDS) -> eval -> overlay."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ...core.data.mot import MotSequence
from ...core.data.synth import SynthConfig, generate
from ...core.tracking.components import components_overrides
from ..options import add_domain_option, default_config, terminate_as_exit
from .overlay import tracks_by_frame

HELP = "synth -> track -> eval -> overlay on the default synthetic scene"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out-dir", type=Path, default=Path("demo_output"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", type=Path, default=default_config(), help="ROS 2 params file for every node")
    parser.add_argument("--detector", default="public", choices=("public", "regions", "hog"),
                        help="detection_node backend without a model file: public relays the scene's own "
                             "detections from the bag (default), regions detects from the Otsu segmentation")
    parser.add_argument("--model", default=None,
                        help="detector model for detection_node instead (.onnx YOLOX, .cfg Darknet, .npz cnn_svm)")
    parser.add_argument("--components", default="kalman,fct,pso,memory",
                        help="tracker components, comma list of kalman,fct,pso,memory")
    add_domain_option(parser)


def detection_parameters(detector: str, model: str | None) -> dict[str, str]:
    """Return the detection_node parameters of ``--detector`` / ``--model`` (the backend from the model's suffix)."""
    if not model:
        return {"backend": detector}
    backend = {".onnx": "onnx", ".cfg": "darknet", ".npz": "cnn_svm"}.get(Path(model).suffix.lower())
    if backend is None:
        raise ValueError(f"--model {model}: expected a .onnx, .cfg (Darknet) or .npz (cnn_svm) file")
    return {"backend": backend, "model_path": str(Path(model).resolve())}


def run(args: argparse.Namespace) -> int:
    """Run the demo into ``--out-dir``; print the metrics and a JSON summary of what was written."""
    from ...bags import BagOptions, mot2bag
    from ...core.data.evaluation import evaluate, write_evaluation
    from ...core.data.overlay import write_overlay_video
    from ...graph import (
        GraphConfig,
        claim_output_dir,
        latency_summary,
        remove_earlier_output,
        ros_environment,
        run_graph,
    )

    # A folder this command did not write is refused whole; in its own, it replaces its earlier outputs.
    out = claim_output_dir(Path(args.out_dir), "demo")
    env = ros_environment(args.domain_id)
    started = time.perf_counter()
    root = generate(SynthConfig(seed=args.seed), out / "data")
    sequence = MotSequence(root)
    bag = out / "bag"
    if bag.exists() or bag.is_symlink():
        remove_earlier_output(bag, out, "demo")
    mot2bag(root, bag, BagOptions(start_time=1.0))
    result_path = out / "results" / f"{sequence.name}.txt"
    player_log, tracker_report = out / "player_publish_times.json", out / "tracker_report.json"
    node_parameters = {"bag_player": {"publish_log_path": str(player_log)},
                       "tracker_node": {"report_path": str(tracker_report)},
                       "detection_node": detection_parameters(args.detector, args.model)}
    components = components_overrides(args.components)
    node_parameters["tracker_node"].update(dict(c.split("=", 1) for c in components))
    config = GraphConfig(bag_path=bag, output_path=result_path, params_file=args.config,
                         frame_rate=sequence.info.frame_rate, start_time=1.0, log_dir=out / "logs",
                         node_parameters=node_parameters)
    result_path.parent.mkdir(exist_ok=True)
    with terminate_as_exit():
        run_graph(config, env, timeout=300)  # every frame answered, or an error naming what was not
    evaluation = evaluate([root], [result_path])
    write_evaluation(evaluation, out / "metrics.json", out / "metrics.md")
    by_frame = tracks_by_frame(result_path)
    video = write_overlay_video(out / "overlay.mp4", sequence.frames(), by_frame, sequence.info.frame_rate)
    latency = latency_summary(player_log, tracker_report, config.image_topic)
    print(evaluation.to_markdown(), end="")
    print(json.dumps({
        "sequence": str(root), "bag": str(bag), "tracks": str(result_path),
        "metrics_json": str(out / "metrics.json"), "metrics_markdown": str(out / "metrics.md"),
        "overlay_video": str(video), "node_logs": str(out / "logs"), "live_graph": latency,
        "seconds": round(time.perf_counter() - started, 1)}, indent=2))
    return 0
