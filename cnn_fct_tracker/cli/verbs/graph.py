# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct graph``: play bags through the live node graph on this machine and record the tracks.

One bag: one pipeline in the root namespace. Several cameras (``--cameras K`` or K bags): one pipeline each in
``/cam0 ...``. The lab's ``cnn-fct-lab graph`` takes the same arguments plus ``--hosts`` (:func:`run_pipelines`).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ...core.data.mot import check_output
from ..options import add_domain_option, add_processes_option, one_process, terminate_as_exit

HELP = "run the node graph on a bag (one process, or one per node), record the tracks"

#: Most camera pipelines ``cnn-fct graph --cameras`` runs at once (five processes each).
MAX_CAMERAS = 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("bag", type=Path, nargs="+", help="rosbag2 folder; several: one camera pipeline each")
    parser.add_argument("--out", type=Path, required=True,
                        help="MOTChallenge result file; with several cameras a folder receiving cam0.txt, ...")
    parser.add_argument("--cameras", type=int, default=None,
                        help="K camera pipelines in ROS namespaces /cam0.. (one bag replayed K times, or K bags)")
    parser.add_argument("--params-file", type=Path, default=None)
    parser.add_argument("--image-topic", default="/camera/image_raw")
    parser.add_argument("--image-transport", choices=("auto", "raw", "compressed"), default="auto",
                        help="auto: raw images on --image-topic, else CompressedImage on IMAGE_TOPIC/compressed")
    parser.add_argument("--fps", type=float, required=True, help="frame rate of the bag's sequence")
    parser.add_argument("--start-time", type=float, default=1.0)
    parser.add_argument("--rate", type=float, default=1.0)
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--drain", type=float, default=10.0,
                        help="at most this many seconds to wait, after the last message, for the last frames")
    parser.add_argument("--log-dir", type=Path, default=Path("graph_logs"))
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the run's live_graph block there (as make demo prints it): frames "
                             "published and answered, latency and tracker p50/p95 in ms, the tracker's counters")
    add_processes_option(parser)  # the same topics and tracks either way
    parser.add_argument("--live", action="store_true",
                        help="as a camera: detection_node and tracker_node drop what comes while busy (newest frame "
                             "wins); the run succeeds when every frame is answered or counted as dropped, and the "
                             "result has no rows for the dropped ones; default: drop_when_busy:=false, every frame "
                             "answered")
    add_domain_option(parser)


def graph_outputs(bags: list[Path], cameras: int | None, out: Path) -> tuple[list[Path], list[str]]:
    """Return the result file and ROS namespace of every pipeline, checking the options.

    One bag without ``cameras``: ``out`` is the result file, root namespace. Otherwise K pipelines
    (``cameras``, or one per bag) in ``/cam0 ...``, ``out`` a folder receiving ``cam0.txt ...`` (made here).
    """
    if cameras is None and len(bags) == 1:
        return [out], [""]
    cameras = len(bags) if cameras is None else cameras
    if not 1 <= cameras <= MAX_CAMERAS:
        raise ValueError(f"--cameras must be in 1..{MAX_CAMERAS}, got {cameras}")
    if len(bags) not in (1, cameras):
        raise ValueError(f"--cameras {cameras} with {len(bags)} bags: give one bag (replayed {cameras} times) "
                         f"or {cameras} bags")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: with several cameras it is a folder (for cam0.txt, ...), but it is a file")
    if any(out.resolve() == Path(bag).resolve() for bag in bags):
        raise ValueError(f"--out {out} is an input bag folder; choose another folder")
    if not out.is_dir():
        if not out.parent.is_dir():
            raise ValueError(f"--out {out}: its folder {out.parent} does not exist")
        out.mkdir()
    return [out / f"cam{k}.txt" for k in range(cameras)], [f"/cam{k}" for k in range(cameras)]


def check_numbers(args: argparse.Namespace) -> None:
    """Refuse, naming the option, a number the nodes would refuse only once the graph was up (ValueError)."""
    from ...node_parameters import BAG_PLAYER, TRACK_RECORDER

    rate, fps = BAG_PLAYER["rate"], TRACK_RECORDER["frame_rate"]
    for option, value, low, high in (("--rate", args.rate, rate.minimum, rate.maximum),
                                     ("--fps", args.fps, fps.minimum, fps.maximum),
                                     ("--start-time", args.start_time, 0.0, 2.0 ** 32),
                                     ("--timeout", args.timeout, 1e-3, 1e7), ("--drain", args.drain, 0.0, 1e7)):
        if not math.isfinite(value) or not low <= value <= high:
            raise ValueError(f"{option} must be a number in [{low:g}, {high:g}], got {value:g}")


def run_pipelines(args: argparse.Namespace, deployment=None) -> list:
    """Run the pipelines of :func:`add_arguments`' options where ``deployment`` places them (None: here).

    Prints one line per result written; returns the ``GraphRun`` of every pipeline.
    """
    from ...graph import GraphConfig, GraphError, image_input, ros_environment, run_graphs

    check_numbers(args)
    in_one_process = one_process(args, elsewhere=deployment is not None)
    for bag in args.bag:  # images there, of the transport asked, before anything starts
        try:
            image_input(bag, args.image_topic, args.image_transport)
        except GraphError as error:
            raise ValueError(str(error)) from error
    json_path = args.json
    if json_path is not None:
        check_output(json_path, list(args.bag) + [args.out, args.params_file], what="--json")
    outputs, namespaces = graph_outputs(list(args.bag), args.cameras, args.out)
    bags = list(args.bag) * len(outputs) if len(args.bag) == 1 else list(args.bag)
    log_dirs = [Path(args.log_dir) / namespace.strip("/") if namespace else Path(args.log_dir)
                for namespace in namespaces]
    configs = [GraphConfig(bag_path=bag, output_path=output, params_file=args.params_file,
                           image_topic=args.image_topic, frame_rate=args.fps, start_time=args.start_time,
                           rate=args.rate, namespace=namespace, image_transport=args.image_transport,
                           log_dir=log_dir, node_parameters=timing_parameters(log_dir) if json_path is not None else {},
                           one_process=in_one_process, live=args.live)
                for bag, output, namespace, log_dir in zip(bags, outputs, namespaces, log_dirs)]
    # Succeeds only if every frame of every bag was answered; the results are renamed into place only then.
    with terminate_as_exit():
        runs = run_graphs(configs, ros_environment(args.domain_id), timeout=args.timeout, drain=args.drain,
                          deployment=deployment, show_progress=True)
    for graph_run in runs:
        if graph_run.answered < graph_run.frames:
            drops = ", ".join(f"{name} {count}" for name, count in graph_run.dropped.items())
            answered = f"{graph_run.answered} of {graph_run.frames} frames answered, the others dropped while busy " \
                       f"({drops})"
        else:
            answered = f"all {graph_run.frames} frames answered"
        print(f"{graph_run.output_path} written: {answered} in {graph_run.seconds:.1f} s; logs in {args.log_dir}")
    if json_path is not None:
        write_live_graph(json_path, configs, runs)
        print(f"{json_path} written: the live_graph block")
    return runs


def timing_parameters(log_dir: Path) -> dict[str, dict[str, str]]:
    """Return the node parameters that make a run's timing readable: the player's publish log, the nodes' reports."""
    return {"bag_player": {"publish_log_path": str(log_dir / "player_publish_times.json")},
            "detection_node": {"report_path": str(log_dir / "detector_report.json")},
            "tracker_node": {"report_path": str(log_dir / "tracker_report.json")}}


def write_live_graph(path: Path, configs: list, runs: list) -> None:
    """Write the ``live_graph`` block of every pipeline (one pipeline: the block itself; several: by namespace)."""
    from ...core.data.mot import atomic_write_text
    from ...graph import image_input
    from ...run_outputs import latency_summary

    blocks = {}
    for config, graph_run in zip(configs, runs):
        log_dir = Path(config.log_dir)
        _, topic = image_input(Path(config.bag_path), config.image_topic, config.image_transport)
        block = latency_summary(log_dir / "player_publish_times.json", log_dir / "tracker_report.json", topic,
                                log_dir / "detector_report.json")
        block.update(frames=graph_run.frames, seconds=graph_run.seconds,
                     frames_dropped_busy=dict(graph_run.dropped))
        blocks[config.namespace.strip("/") or "root"] = block
    document = {"live_graph": blocks["root"] if list(blocks) == ["root"] else blocks}
    atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def run(args: argparse.Namespace) -> int:
    """Run the pipelines here; print the results written."""
    run_pipelines(args)
    return 0
