# SPDX-License-Identifier: Apache-2.0
r"""The live graph at camera rate with a real detector and the full tracker (OSNet re-ID).

One run: a MOTChallenge sequence of ../shared as a bag, played at its native rate or at ``--fps-out``, through
bag_player -> detection_node -> tracker_node (FCT + PSO + memory + CNN) -> track_recorder. Prints one
JSON line (frames published / answered, latency image published -> tracks published p50/p95, tracker
processing p50/p95, counters incl. frames dropped on purpose, HOTA when every frame was answered) and appends
it to ``OUT_DIR/results.jsonl``::

    .venv/bin/python tools/benchmarks/realtime_graph.py --seq TUD-Stadtmitte --fps-out 30 [--one-process] [--live]

``--preset method`` (the default) runs what ``ros2 launch cnn_fct_tracker pipeline.launch.py`` runs:
``config/method.yaml`` as shipped, its models from the store (``make models``; ``$CNN_FCT_MODELS``), nothing
overridden but the report paths. ``--preset yolox`` is the earlier benchmark: ``config/pipeline.yaml`` with
YOLOX-nano and OSNet from ``--shared``'s models, two OSNet sessions, crops at the file's 256x128 (add
``--set tracker_node:embedding.input_height=192 --set tracker_node:embedding.input_width=96`` for camera rate).

``--one-process`` runs the three stages as one ``pipeline_process`` (in-memory hand-off); ``--live`` lets
detection_node and tracker_node drop what comes while they are busy (``drop_when_busy``, newest frame wins,
drops counted) as for a camera; without it nothing is dropped (a replay scored).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PRESETS = ("method", "yolox")


def preset_parameters(preset: str, models: Path) -> tuple[Path, dict[str, dict[str, str]], list[Path]]:
    """Return the params file, the node parameters over it and the model files ``preset`` needs.

    ``method``: ``config/method.yaml`` unchanged (its store names resolve in the nodes). ``yolox``: the skeleton
    file with YOLOX-nano and the full tracker on OSNet, the models from ``models`` (a folder of ../shared).
    """
    if preset == "method":
        from cnn_fct_tracker.core import model_store
        from cnn_fct_tracker.core.runtime.method import METHOD_DETECTOR

        needed = [model_store.trained_path(METHOD_DETECTOR["model_path"])]
        reid = model_store.KNOWN_MODELS[model_store.DEFAULT_REID_MODEL]
        needed.append(model_store.installed_path(model_store.DEFAULT_REID_MODEL)
                      or model_store.store_dir() / reid.main_file)
        return REPO / "config" / "method.yaml", {"detection_node": {}, "tracker_node": {}}, needed
    yolox, osnet = models / "yolox_nano.onnx", models / "osnet_x0_25_msmt17.onnx"
    return REPO / "config" / "pipeline.yaml", {
        "detection_node": {"backend": "onnx", "model_path": str(yolox), "threads": "1"},
        "tracker_node": {"use_fct": "true", "fct.search": "pso", "use_memory": "true", "use_cnn": "true",
                         # One thread a session, the crops split over two sessions (the same
                         # features; the network's half of a frame on both cores: docs/realtime.md).
                         "embedding.backend": "onnx", "embedding.threads": "1",
                         "embedding.parallel_sessions": "2", "embedding.model_path": str(osnet)}}, [yolox, osnet]


def tracks_from_bag(bag: Path, fps: float, result: Path) -> Path | None:
    """Write the MOTChallenge result of a track_recorder bag (frame k has stamp 1 s + (k - 1) / fps); None if absent."""
    from cnn_fct_tracker import ros_conversions as conv
    from cnn_fct_tracker.bags import read_bag, typestore
    from cnn_fct_tracker.core.data.mot import format_results

    if not bag.exists():
        return None
    store, rows = typestore(), []
    for message in read_bag(bag):
        msg = store.deserialize_cdr(message.data, message.msgtype)
        frame = round((msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9 - 1.0) * fps) + 1
        rows.append((frame, conv.msg_to_tracks(msg)))
    result.write_text(format_results(sorted(rows, key=lambda row: row[0])))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=Path(os.environ.get("CNN_FCT_SHARED", REPO.parent / "shared")))
    parser.add_argument("--seq", default="TUD-Stadtmitte", help="a sequence of shared/data/mot15/train")
    parser.add_argument("--fps-out", type=float, default=0.0, help="replay rate in frames/s (0: the native one)")
    parser.add_argument("--preset", choices=PRESETS, default="method",
                        help="method: config/method.yaml on the store's models (the launch default); yolox: the "
                             "skeleton file with YOLOX-nano and OSNet from --shared")
    parser.add_argument("--set", action="append", default=[], metavar="NODE:NAME=VALUE",
                        help="a node parameter, e.g. tracker_node:drop_when_busy=true (repeatable)")
    parser.add_argument("--one-process", action="store_true", help="the stages in one process (pipeline_process)")
    parser.add_argument("--live", action="store_true", help="drop_when_busy on detection_node and tracker_node")
    parser.add_argument("--tag", default="run")
    parser.add_argument("--out-dir", type=Path, default=Path("realtime_output"))
    args = parser.parse_args(argv)
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.evaluation import evaluate
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.graph import GraphConfig, GraphError, latency_summary, ros_environment, run_graphs
    from cnn_fct_tracker.run_outputs import claim_output_dir

    seq_dir = args.shared / "data" / "mot15" / "train" / args.seq
    params_file, parameters, needed = preset_parameters(args.preset, args.shared / "models")
    missing = [str(path) for path in [seq_dir, *needed] if not path.exists()]
    if missing:
        hint = "make models (or cnn-fct models install --from DIR|URL)" if args.preset == "method" else "--shared"
        print(f"realtime_graph: {', '.join(missing)} not found ({hint})", file=sys.stderr)
        return 2
    for item in args.set:
        node, _, assignment = item.partition(":")
        name, sep, value = assignment.partition("=")
        if node not in parameters or not sep or not name:
            print(f"realtime_graph: --set {item!r} is not detection_node|tracker_node:NAME=VALUE", file=sys.stderr)
            return 2
        parameters[node][name] = value
    # The out-dir is this script's (a marker file); a run of the same tag replaces its earlier files, the bag is
    # reused, results.jsonl gathers every run. A folder someone else filled is refused whole.
    try:
        root = claim_output_dir(args.out_dir, "realtime-graph", program="benchmarks/realtime_graph.py")
    except ValueError as refused:
        print(f"realtime_graph: {refused}", file=sys.stderr)
        return 2
    out = root / args.seq / args.tag
    if out.is_dir() and not out.is_symlink():
        shutil.rmtree(out)  # this script's earlier run of the tag, inside its own claimed folder
    out.mkdir(parents=True)
    bag = root / args.seq / "bag"
    if not bag.exists():
        mot2bag(seq_dir, bag, BagOptions(start_time=1.0))
    sequence = MotSequence(seq_dir)
    fps = sequence.info.frame_rate
    parameters["tracker_node"]["report_path"] = str(out / "tracker.json")
    parameters["detection_node"]["report_path"] = str(out / "detector.json")
    config = GraphConfig(bag_path=bag, output_path=out / f"{args.seq}.txt",
                         params_file=params_file,
                         frame_rate=fps, start_time=1.0, rate=args.fps_out / fps if args.fps_out else 1.0,
                         log_dir=out / "logs", one_process=args.one_process, live=args.live, node_parameters={
                             **parameters, "bag_player": {"publish_log_path": str(out / "published.json")},
                             "track_recorder": {"bag_path": str(out / "tracks_bag")}})
    error = ""
    try:
        run_graphs([config], ros_environment(), timeout=600, drain=15)
    except GraphError as failure:  # frames not answered (dropped on purpose, or lost): measured, not refused
        error = str(failure)[:400]
    summary = latency_summary(out / "published.json", out / "tracker.json", "/camera/image_raw")
    detector = json.loads((out / "detector.json").read_text()) if (out / "detector.json").is_file() else {}
    detector = detector.get("counters", detector)
    keep = ("unpaired_detections", "lost_messages", "gaps", "images_in", "detections_in", "image_timeouts",
            "frames_dropped_busy")
    result = {"seq": args.seq, "preset": args.preset, "fps_out": args.fps_out or fps, "set": args.set,
              "one_process": args.one_process,
              "live": args.live,
              "published": summary["frames_published"],
              "answered": summary["tracks_messages"], "latency_p50": summary["latency_ms_median"],
              "latency_p95": summary["latency_ms_p95"], "tracker_p50": summary["tracker_processing_ms_median"],
              "tracker_p95": summary["tracker_processing_ms_p95"],
              "counters": {k: v for k, v in summary["counters"].items() if v and k in keep},
              "detector_dropped_busy": detector.get("frames_dropped_busy", 0),
              # A replay whose player held (the graph max_unanswered frames behind) ran slower than --fps-out.
              "replay_holds": summary.get("replay_holds", 0), "replay_held_s": summary.get("replay_held_s", 0.0),
              "load": round(os.getloadavg()[0], 2), "error": error}
    # Scored also when frames were dropped: the tracks recorded as they came (a dropped frame has none).
    scored = out / f"{args.seq}.txt" if not error else tracks_from_bag(out / "tracks_bag", fps, out / "recorded.txt")
    if scored is not None:
        metrics = evaluate([seq_dir], [scored]).metrics[args.seq]
        result.update(HOTA=round(metrics["HOTA"] * 100, 1), IDF1=round(metrics["IDF1"] * 100, 1),
                      IDSW=int(metrics["IDSW"]))
    print(json.dumps(result))
    with (root / "results.jsonl").open("a") as stream:
        stream.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
