# SPDX-License-Identifier: Apache-2.0
"""The ``cnn-fct`` command line: synth, track, eval, overlay and demo.

Every sub-command works without ROS; ``demo`` chains the others on a generated scene.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .core import config_io
from .core.data.mot import MotFormatError, MotSequence, check_output, load_results, write_results
from .core.data.synth import SCENARIOS, SynthConfig, generate
from .core.detection.detectors import BACKENDS, DetectorConfig, ModelLoadError
from .core.tracking.components import COMPONENTS, components_overrides  # noqa: F401 (re-exported)
from .core.tracking.tracker import TrackerConfig
from .progress import PROGRESS_ENV, progress, progress_enabled

LOGGER = logging.getLogger("cnn_fct_tracker")
DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "pipeline.yaml"


#: Parameters a node section of a params file may hold besides its config dataclass's fields: the node's own
#: (read by the node, not by the command line) and rclpy's. Anything else in ``--config`` is a typo to report.
NODE_ONLY_PARAMETERS = {  # test_nodes checks these against what the nodes declare
    "tracker_node": {"use_image", "frame_rate", "pairing_cache_size", "reset_jump", "max_detections",
                     "max_image_pixels", "report_path", "image_timeout", "classes", "drop_when_busy",
                     "defer_learning"},
    "detection_node": {"max_image_pixels", "report_path", "drop_when_busy"},
}
COMMON_NODE_PARAMETERS = {"use_sim_time", "start_type_description_service", "autostart", "exit_on_configure_failure",
                          "image_reliability", "image_depth", "image_transport"}
NODE_PARAMETER_PREFIXES = {"tracker_node": ("qos_overrides.", "diagnostics.", "ground."),
                           "detection_node": ("qos_overrides.", "segmentation.", "diagnostics.")}


def _config_file_values(path: Path, config_type: type, node_name: str) -> dict:
    """Return the ``node_name`` section of a params file; unknown keys are an error naming them."""
    values = config_io.load_yaml_parameters(path, node_name)
    known = set(config_io.flatten(config_type()))
    allowed = known | NODE_ONLY_PARAMETERS.get(node_name, set()) | COMMON_NODE_PARAMETERS
    prefixes = NODE_PARAMETER_PREFIXES.get(node_name, ())
    if node_name == "detection_node":
        from .core.detection.segmentation import SegmentationConfig

        allowed |= {f"segmentation.{k}" for k in config_io.flatten(SegmentationConfig())}
        prefixes = ("qos_overrides.", "diagnostics.")
    unknown = sorted(k for k in values if k not in allowed and not k.startswith(prefixes))
    if unknown:
        raise ValueError(config_io.unknown_keys_message(f"{path} [{node_name}]", unknown, sorted(allowed)))
    return {k: v for k, v in values.items() if k in known}


def _stage_config(args: argparse.Namespace, config_type: type, node_name: str, overrides: list[str] | None):
    values: dict = {}
    if args.config:
        values.update(_config_file_values(args.config, config_type, node_name))
        try:  # the file alone first, so that its errors name it (the nodes read it alone too)
            config_io.build(config_type, values)
        except ValueError as error:
            raise ValueError(f"{args.config} [{node_name}]: {error}") from None
    for assignment in overrides or []:
        if "=" not in assignment:
            raise ValueError(f"expected NAME=VALUE, got {assignment!r}")
        key, value = assignment.split("=", 1)
        values[key] = value
    return config_io.build(config_type, values)


def _tracker_config(args: argparse.Namespace) -> TrackerConfig:
    reid = [f"embedding.model_path={args.reid_model}"] if getattr(args, "reid_model", None) else []
    return _stage_config(args, TrackerConfig, "tracker_node",
                         components_overrides(getattr(args, "components", None)) + reid + (args.set or []))


def _detector_config(args: argparse.Namespace) -> DetectorConfig:
    overrides = [f"backend={args.detector}"] + ([f"model_path={args.model}"] if args.model else [])
    return _stage_config(args, DetectorConfig, "detection_node", overrides + (args.detector_set or []))


def _add_tracker_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="ROS 2 params file; the tracker_node section is used (default: none)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="override one tracker parameter, e.g. --set max_age_seconds=2 (repeatable)")
    parser.add_argument("--components", default=None,
                        help="comma list of kalman,fct,cnn,pso,memory,cmc (default: as configured; kalman only)")
    parser.add_argument("--reid-model", default=None,
                        help="appearance model for the cnn component: a re-ID .onnx (e.g. OSNet) or a "
                             "train-detector .npz with --set embedding.backend=cnn_svm")
    parser.add_argument("--detector", default="public", choices=BACKENDS,
                        help="detection backend (default: public, the sequence's det/det.txt)")
    parser.add_argument("--model", default=None, help="model file for the onnx and darknet backends")
    parser.add_argument("--detector-set", action="append", metavar="NAME=VALUE",
                        help="override one detector parameter, e.g. --detector-set score_threshold=0.2")


def _sequence_inputs(sequence: MotSequence) -> list[Path]:
    """Return the files and folders a command reads from a sequence (an output must be none of them)."""
    return [sequence.root / "seqinfo.ini", sequence.det_path, sequence.gt_path, sequence.image_dir,
            sequence.video_path]


@contextlib.contextmanager
def _terminate_as_exit():
    """Turn SIGTERM into ``SystemExit`` while the block runs, so that its ``finally`` clean-ups run."""
    def handler(signum, frame):
        raise SystemExit(128 + signum)

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _progress_switch(off: bool):
    """Check ``CNN_FCT_PROGRESS``; with ``off`` (``--no-progress``) set it to 0 while the command runs.

    The variable, not an argument, so that every bar of the command is off, in this process and in the
    processes it starts, without each command passing a flag down.
    """
    progress_enabled()  # a bad value is an error naming the variable, before any work
    if not off:
        yield
        return
    previous = os.environ.get(PROGRESS_ENV)
    os.environ[PROGRESS_ENV] = "0"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(PROGRESS_ENV, None)
        else:
            os.environ[PROGRESS_ENV] = previous


def cmd_synth(args: argparse.Namespace) -> int:
    scenarios = tuple(s for s in args.scenarios.split(",") if s) if args.scenarios != "all" else SCENARIOS
    config = SynthConfig(name=args.name, seed=args.seed, num_frames=args.frames, width=args.width,
                         height=args.height, frame_rate=args.fps, num_walkers=args.walkers, scenarios=scenarios,
                         det_position_noise=args.det_noise, det_miss_rate=args.det_miss_rate,
                         det_false_positives=args.det_false_positives)
    check_output(Path(args.out_dir) / config.name, folder=True, what="synth output")
    with _terminate_as_exit():
        root = generate(config, args.out_dir)
    print(root)
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    from .core.runtime.pipeline import track_sequence

    sequence = MotSequence(args.sequence)
    check_output(args.out, _sequence_inputs(sequence) + [args.config, args.model, args.reid_model])
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    tracker_config, detector_config = _tracker_config(args), _detector_config(args)
    total = sequence.info.length if args.max_frames is None else min(args.max_frames, sequence.info.length)
    with progress(total, f"track {sequence.name}") as bar:
        run = track_sequence(sequence, tracker_config, detector_config, max_frames=args.max_frames,
                             on_frame=bar.update_to)
    write_results(args.out, run.rows)
    median = float(np.median(run.tracker_ms)) if len(run.tracker_ms) else 0.0
    detector = float(np.median(run.detector_ms)) if len(run.detector_ms) else 0.0
    print(f"{args.out}: {len(run.rows)} frames, tracker median {median:.3f} ms/frame, "
          f"detector median {detector:.3f} ms/frame")
    return 0


def _result_files(sequences: list[MotSequence], results: list[Path]) -> list[Path]:
    if len(results) == 1 and results[0].is_dir():
        return [results[0] / f"{s.name}.txt" for s in sequences]
    return results


def cmd_eval(args: argparse.Namespace) -> int:
    from .core.data.evaluation import evaluate, write_evaluation

    sequences = [MotSequence(p) for p in args.sequences]
    results = _result_files(sequences, args.results)
    if args.markdown and not args.json:
        raise ValueError("--markdown needs --json as well")
    inputs = [path for s in sequences for path in _sequence_inputs(s)] + list(results)
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path is not None:
            check_output(path, inputs, what=option)
    if args.json and args.markdown and Path(args.json).resolve() == Path(args.markdown).resolve():
        raise ValueError(f"--json and --markdown are the same file {args.json}")
    evaluation = evaluate([s.root for s in sequences], results)
    if args.json:
        write_evaluation(evaluation, args.json, args.markdown)
    print(evaluation.to_markdown(), end="")
    return 0


def tracks_by_frame(result_path: Path, max_frame: int | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Read a result file as ``frame -> (track_ids, boxes_tlwh)``, what the overlay draws.

    Strict: integer IDs unique in a frame; with ``max_frame`` (the sequence's seqLength) a later frame is an error.
    """
    frames, ids, boxes, _ = load_results(result_path, max_frame)
    return {int(f): (ids[frames == f], boxes[frames == f]) for f in np.unique(frames)}


def cmd_overlay(args: argparse.Namespace) -> int:
    from .core.data.overlay import write_overlay_video

    sequence = MotSequence(args.sequence)
    check_output(args.out, _sequence_inputs(sequence) + [args.results])
    if Path(args.out).suffix.lower() not in (".mp4", ".avi"):
        raise ValueError(f"--out {args.out}: expected a .mp4 or .avi file name")
    by_frame = tracks_by_frame(args.results, sequence.info.length)
    if not sequence.has_images:
        raise MotFormatError(sequence.root, "sequence has no images to draw on")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    last = sequence.check_frames(args.max_frames)  # a missing frame is an error, never a shorter video
    with _terminate_as_exit():
        path = write_overlay_video(args.out, sequence.frames(1, last), by_frame, sequence.info.frame_rate)
    print(path)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Synth -> mot2bag -> live node graph (separate processes over DDS) -> eval -> overlay."""
    from .bags import BagOptions, mot2bag
    from .core.data.evaluation import evaluate, write_evaluation
    from .core.data.overlay import write_overlay_video
    from .graph import GraphConfig, claim_output_dir, latency_summary, remove_earlier_output, ros_environment, run_graph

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
                       "tracker_node": {"report_path": str(tracker_report)}}
    if args.model:
        backend = {".onnx": "onnx", ".cfg": "darknet", ".npz": "cnn_svm"}.get(Path(args.model).suffix.lower())
        if backend is None:
            raise ValueError(f"--model {args.model}: expected a .onnx, .cfg (Darknet) or .npz (cnn_svm) file")
        node_parameters["detection_node"] = {"backend": backend, "model_path": str(Path(args.model).resolve())}
    else:
        node_parameters["detection_node"] = {"backend": args.detector}
    components = components_overrides(args.components)
    node_parameters["tracker_node"].update(dict(c.split("=", 1) for c in components))
    config = GraphConfig(bag_path=bag, output_path=result_path, params_file=args.config,
                         frame_rate=sequence.info.frame_rate, start_time=1.0, log_dir=out / "logs",
                         node_parameters=node_parameters)
    result_path.parent.mkdir(exist_ok=True)
    with _terminate_as_exit():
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


def cmd_mot2bag(args: argparse.Namespace) -> int:
    from .bags import BagOptions, mot2bag

    options = BagOptions(storage=args.storage, start_time=args.start_time, frame_id=args.frame_id,
                         image_topic=args.image_topic, max_frames=args.max_frames,
                         include_images=not args.no_images, compressed=args.compressed,
                         jpeg_quality=args.jpeg_quality)
    check_output(args.out, _sequence_inputs(MotSequence(args.sequence)), folder=True, what="OUT_BAG")
    with _terminate_as_exit():
        print(mot2bag(args.sequence, args.out, options))
    return 0


#: Most camera pipelines ``cnn-fct graph --cameras`` runs at once (five processes each).
MAX_CAMERAS = 16


def _graph_outputs(args: argparse.Namespace) -> tuple[list[Path], list[str]]:
    """Return the result file and ROS namespace of every pipeline of ``cnn-fct graph``, checking the options.

    One bag without ``--cameras``: ``--out`` is the result file, root namespace. Otherwise K pipelines
    (``--cameras K``, or one per bag) in ``/cam0 ...``, ``--out`` a folder receiving ``cam0.txt ...``.
    """
    bags, cameras = list(args.bag), args.cameras
    if cameras is None and len(bags) == 1:
        return [args.out], [""]
    cameras = len(bags) if cameras is None else cameras
    if not 1 <= cameras <= MAX_CAMERAS:
        raise ValueError(f"--cameras must be in 1..{MAX_CAMERAS}, got {cameras}")
    if len(bags) not in (1, cameras):
        raise ValueError(f"--cameras {cameras} with {len(bags)} bags: give one bag (replayed {cameras} times) "
                         f"or {cameras} bags")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: with several cameras it is a folder (for cam0.txt, ...), but it is a file")
    if any(out.resolve() == Path(bag).resolve() for bag in bags):
        raise ValueError(f"--out {out} is an input bag folder; choose another folder")
    if not out.is_dir():
        if not out.parent.is_dir():
            raise ValueError(f"--out {out}: its folder {out.parent} does not exist")
        out.mkdir()
    return [out / f"cam{k}.txt" for k in range(cameras)], [f"/cam{k}" for k in range(cameras)]


def cmd_graph(args: argparse.Namespace) -> int:
    """Play bags through the live node graph and record the tracks (nodes as processes, maybe across hosts)."""
    from .graph import GraphConfig, GraphError, image_input, place_nodes, ros_environment, run_graphs
    from .hosts import HostsConfig

    hosts = None
    if args.hosts is not None:
        hosts = [name.strip() for name in args.hosts.split(",")]
        HostsConfig(tuple(hosts))  # names checked before any work
        placement = place_nodes(hosts)
    for bag in args.bag:  # images there, of the transport asked, before anything starts
        try:
            image_input(bag, args.image_topic, args.image_transport)
        except GraphError as error:
            raise ValueError(str(error)) from error
    outputs, namespaces = _graph_outputs(args)
    bags = list(args.bag) * len(outputs) if len(args.bag) == 1 else list(args.bag)
    configs = [GraphConfig(bag_path=bag, output_path=output, params_file=args.params_file,
                           image_topic=args.image_topic, frame_rate=args.fps, start_time=args.start_time,
                           rate=args.rate, namespace=namespace, image_transport=args.image_transport,
                           log_dir=Path(args.log_dir) / namespace.strip("/") if namespace else args.log_dir)
                for bag, output, namespace in zip(bags, outputs, namespaces)]
    # Succeeds only if every frame of every bag was answered; the results are renamed into place only then.
    with _terminate_as_exit():
        runs = run_graphs(configs, ros_environment(args.domain_id), timeout=args.timeout, drain=args.drain,
                          hosts=hosts, show_progress=True)
    for run in runs:
        print(f"{run.output_path} written: all {run.frames} frames answered in {run.seconds:.1f} s; "
              f"logs in {args.log_dir}")
    if hosts:
        where = {host: [name for name, on in placement.items() if on == host] for host in hosts}
        for host, link in runs[0].link_bytes.items():
            print(f"host {host} ({', '.join(where[host])}): its link carried {link.sent} bytes out, "
                  f"{link.received} bytes in")
    return 0


PARAMS_HEADER = ("# Defaults of every stage, one section per node, written by `cnn-fct params` from the config\n"
                 "# dataclasses (a test checks they agree). Used by `ros2 launch`, `cnn-fct graph` and `make demo`.\n")


def default_params_text() -> str:
    """Return the default params file: every stage's defaults."""
    from .core.detection.segmentation import SegmentationConfig

    return config_io.params_file_text({"segmentation_node": SegmentationConfig(),
                                       "detection_node": DetectorConfig(),
                                       "tracker_node": TrackerConfig()}, PARAMS_HEADER)


def cmd_params(args: argparse.Namespace) -> int:
    text = default_params_text()
    if args.out:
        check_output(args.out)
        from .core.data.mot import atomic_write_text
        atomic_write_text(args.out, text)
    else:
        print(text, end="")
    return 0


def cmd_train_detector(args: argparse.Namespace) -> int:
    """Train a CNN + SVM detector; report its quality on frames (or, with --hold-out, a sequence) it never saw."""
    from .core.training import detector_training as cnn_svm

    given = [MotSequence(p) for p in args.sequences]
    check_output(args.out, [path for s in given for path in _sequence_inputs(s)])
    if args.network is not None and args.hold_out is None:
        raise ValueError("--network: trains the cnn_svm_pretrained detector, which needs --hold-out SEQ")
    if args.hold_out is not None:
        return _train_dense_detector(args, cnn_svm, given)
    if not given:
        check_output(args.work_dir / "TRAIN-0", folder=True, what="--work-dir")
    sequences = given or \
        [MotSequence(generate(SynthConfig(name=f"TRAIN-{k}", seed=100 + k, num_frames=80), args.work_dir))
         for k in range(2)]
    frames = 80 if args.frames_per_sequence is None else args.frames_per_sequence
    epochs = 4 if args.epochs is None else args.epochs
    with progress(epochs, "train-detector", unit="epoch") as bar:
        report = cnn_svm.train_on_sequences(sequences, args.out, frames_per_sequence=frames, holdout=args.holdout,
                                            epochs=epochs, seed=args.seed, on_step=bar.update_to)
    print(json.dumps(report, indent=2))
    return 0


def _train_dense_detector(args: argparse.Namespace, training, given: list[MotSequence]) -> int:
    """``train-detector --hold-out SEQ``: the dense detector trained on every labelled sequence but SEQ."""
    found = training.labelled_sequences(args.shared) if args.shared else []
    paths = {Path(p).name: Path(p) for p in found}
    paths.update({s.name: Path(s.root) for s in given})  # sequences named on the command line win
    if not paths:
        raise ValueError(f"--hold-out: no labelled sequences found under --shared {args.shared} and none given")
    if args.network is not None:
        return _train_pretrained_detector(args, list(paths.values()))
    defaults = training.DenseTrainingConfig()
    config = training.DenseTrainingConfig(
        frames_per_sequence=defaults.frames_per_sequence if args.frames_per_sequence is None
        else args.frames_per_sequence, epochs=defaults.epochs if args.epochs is None else args.epochs,
        mining_rounds=args.mining_rounds, seed=args.seed, threads=args.threads)
    # The total is known inside (a second model calibrates the scores when two datasets are trained on).
    with progress(None, f"train-detector --hold-out {args.hold_out}", unit="step") as bar:
        report = training.train_cross_dataset(list(paths.values()), args.hold_out, args.out, config,
                                              eval_frames=args.eval_frames, on_step=bar.update_to)
    print(json.dumps(report, indent=2))
    return 0


def _train_pretrained_detector(args: argparse.Namespace, paths: list[Path]) -> int:
    """``train-detector --hold-out SEQ --network NET.onnx``: the SVM on a pretrained YOLOX's features."""
    from .core.training import pretrained_svm_training as training

    defaults = training.PretrainedSvmTrainingConfig()
    config = training.PretrainedSvmTrainingConfig(
        frames_per_sequence=defaults.frames_per_sequence if args.frames_per_sequence is None
        else args.frames_per_sequence, seed=args.seed, threads=args.threads)
    with progress(None, f"train-detector --hold-out {args.hold_out} --network", unit="step") as bar:
        report = training.train_cross_dataset(paths, args.hold_out, args.network, args.out, config,
                                              eval_frames=args.eval_frames, on_step=bar.update_to)
    print(json.dumps(report, indent=2))
    return 0


def _add_domain_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--domain-id`` to a command that starts a node graph."""
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the graph (default: ROS_DOMAIN_ID if set, else a free random one, so "
                             "that concurrent runs never cross-talk); DDS stays on loopback either way")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cnn-fct", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    parser.add_argument("--no-progress", action="store_true",
                        help=f"no progress bars (they are drawn only on a terminal; {PROGRESS_ENV}=0 does the same)")
    sub = parser.add_subparsers(dest="command", required=True)

    synth = sub.add_parser("synth", help="generate a synthetic MOTChallenge sequence")
    synth.add_argument("out_dir", type=Path)
    synth.add_argument("--name", default="SYNTH-01")
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--frames", type=int, default=150)
    synth.add_argument("--width", type=int, default=640)
    synth.add_argument("--height", type=int, default=480)
    synth.add_argument("--fps", type=float, default=25.0)
    synth.add_argument("--walkers", type=int, default=5)
    synth.add_argument("--scenarios", default="all", help=f"comma list of {','.join(SCENARIOS)}, or all, or ''")
    synth.add_argument("--det-noise", type=float, default=0.03)
    synth.add_argument("--det-miss-rate", type=float, default=0.05)
    synth.add_argument("--det-false-positives", type=float, default=0.3)
    synth.set_defaults(func=cmd_synth)

    track = sub.add_parser("track", help="track a sequence's detections, write MOTChallenge results")
    track.add_argument("sequence", type=Path)
    track.add_argument("--out", type=Path, required=True)
    track.add_argument("--max-frames", type=int, default=None)
    _add_tracker_options(track)
    track.set_defaults(func=cmd_track)

    evaluation = sub.add_parser("eval", help="HOTA/CLEAR/Identity metrics with TrackEval")
    evaluation.add_argument("sequences", type=Path, nargs="+")
    evaluation.add_argument("--results", type=Path, nargs="+", required=True,
                            help="one result file per sequence, or a folder holding SEQNAME.txt files")
    evaluation.add_argument("--json", type=Path, default=None)
    evaluation.add_argument("--markdown", type=Path, default=None)
    evaluation.set_defaults(func=cmd_eval)

    overlay = sub.add_parser("overlay", help="draw a result file on the sequence's frames (mp4)")
    overlay.add_argument("sequence", type=Path)
    overlay.add_argument("results", type=Path)
    overlay.add_argument("--out", type=Path, required=True)
    overlay.add_argument("--max-frames", type=int, default=None)
    overlay.set_defaults(func=cmd_overlay)

    bag = sub.add_parser("mot2bag", help="write a MOTChallenge sequence as a rosbag2 (images, detections, gt)")
    bag.add_argument("sequence", type=Path)
    bag.add_argument("out", type=Path)
    bag.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    bag.add_argument("--start-time", type=float, default=1.0, help="stamp of frame 1 in seconds")
    bag.add_argument("--frame-id", default="camera")
    bag.add_argument("--image-topic", default="/camera/image_raw")
    bag.add_argument("--max-frames", type=int, default=None)
    bag.add_argument("--no-images", action="store_true", help="detections and ground truth only")
    bag.add_argument("--compressed", nargs="?", const="jpeg", choices=("jpeg", "png"), default=None,
                     help="images as sensor_msgs/CompressedImage on IMAGE_TOPIC/compressed (default codec: jpeg)")
    bag.add_argument("--jpeg-quality", type=int, default=95, help="1..100, with --compressed jpeg")
    bag.set_defaults(func=cmd_mot2bag)

    graph = sub.add_parser("graph", help="run the node graph on a bag as processes, record the tracks")
    graph.add_argument("bag", type=Path, nargs="+", help="rosbag2 folder; several: one camera pipeline each")
    graph.add_argument("--out", type=Path, required=True,
                       help="MOTChallenge result file; with several cameras a folder receiving cam0.txt, ...")
    graph.add_argument("--cameras", type=int, default=None,
                       help="K camera pipelines in ROS namespaces /cam0.. (one bag replayed K times, or K bags)")
    graph.add_argument("--hosts", default=None,
                       help="comma list of 1-3 host names (network namespaces, root needed): the camera host "
                            "(player, segmentation, detection), the compute host (tracker), the consumer host "
                            "(recorder); with two names the second runs tracker and recorder")
    graph.add_argument("--params-file", type=Path, default=None)
    graph.add_argument("--image-topic", default="/camera/image_raw")
    graph.add_argument("--image-transport", choices=("auto", "raw", "compressed"), default="auto",
                       help="auto: raw images on --image-topic, else CompressedImage on IMAGE_TOPIC/compressed")
    graph.add_argument("--fps", type=float, required=True, help="frame rate of the bag's sequence")
    graph.add_argument("--start-time", type=float, default=1.0)
    graph.add_argument("--rate", type=float, default=1.0)
    graph.add_argument("--timeout", type=float, default=600.0)
    graph.add_argument("--drain", type=float, default=10.0,
                       help="at most this many seconds to wait, after the last message, for the last frames")
    graph.add_argument("--log-dir", type=Path, default=Path("graph_logs"))
    _add_domain_option(graph)
    graph.set_defaults(func=cmd_graph)

    bench = sub.add_parser("bench", help="benchmark against ByteTrack, OC-SORT and SORT; writes report.md/json")
    bench.add_argument("--shared", default=os.environ.get("CNN_FCT_SHARED", "../shared"))
    bench.add_argument("--out-dir", type=Path, default=Path("bench_output"))
    bench.add_argument("--bench-python", default=None, help="python of the environment with the peers installed")
    bench.add_argument("--config", type=Path, default=DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None)
    bench.add_argument("--frames", type=int, default=None, help="only the first frames of the MOT17 sequences")
    bench.add_argument("--image-frames", type=int, default=None, help="only the first frames of image sequences")
    bench.add_argument("--only", default=None, metavar="SECTIONS",
                       help="comma-separated subset of mot17,cv,images,detectors,speed,pso,scale,cmc (default: all); "
                            "e.g. --only scale for the tracker scale curve alone")
    bench.add_argument("--plots-from", type=Path, default=None, metavar="REPORT.json",
                       help="run nothing: draw the headline plots (HOTA/IDF1/IDSW, ours vs the peers) of a saved "
                            "report.json beside it and link them from the report .md of the same name")
    bench.set_defaults(func=lambda a: __import__("cnn_fct_lab.benchmark", fromlist=["x"]).main_args(a))

    tune = sub.add_parser("tune", help="choose tracker parameters leave-one-sequence-out; writes report.md/json")
    tune.add_argument("sequences", nargs="+", help="MOTChallenge sequence folders with det/det.txt and gt")
    tune.add_argument("--out-dir", type=Path, default=Path("tune_output"))
    _add_tracker_options(tune)  # the parameters the candidates start from, and the detections they track
    tune.add_argument("--grid", default=None, help="YAML mapping of parameter -> values (default: the built-in one)")
    tune.add_argument("--budget", type=int, default=40, help="grid points tried besides the defaults (0: all)")
    tune.add_argument("--seed", type=int, default=0)
    tune.add_argument("--objective", choices=("HOTA", "IDF1"), default="HOTA")
    tune.add_argument("--preset-out", type=Path, default=None,
                      help="write the shipped choice as a params file (tracker_node section)")
    tune.set_defaults(func=lambda a: __import__("cnn_fct_lab.tuning", fromlist=["x"]).main_args(a))

    train = sub.add_parser("train-detector", help="train the CNN + SVM detector; writes one .npz model")
    train.add_argument("sequences", type=Path, nargs="*",
                       help="MOTChallenge sequences (default: synthetic; with --hold-out: added to those of --shared)")
    train.add_argument("--out", type=Path, required=True)
    train.add_argument("--hold-out", default=None, metavar="SEQ",
                       help="train the dense detector (backend cnn_svm_dense) on every labelled sequence but SEQ "
                            "(a name such as PETS09-S2L1, or MOT17 for all MOT17 ones) and score it on SEQ")
    train.add_argument("--network", type=Path, default=None, metavar="NET.onnx",
                       help="with --hold-out: train backend cnn_svm_pretrained instead, a linear SVM on the hidden "
                            "features of this pretrained YOLOX network (e.g. ../shared/models/yolox_nano.onnx; the "
                            "model file holds a copy of it)")
    train.add_argument("--shared", default=os.environ.get("CNN_FCT_SHARED", "../shared"),
                       help="where the labelled sequences are found for --hold-out (data/mot15, data/mot17)")
    train.add_argument("--eval-frames", type=int, default=None, help="with --hold-out: score only the first frames")
    train.add_argument("--mining-rounds", type=int, default=2, help="with --hold-out: hard-negative mining rounds")
    train.add_argument("--threads", type=int, default=1,
                       help="with --hold-out: torch threads (onnxruntime threads with --network)")
    train.add_argument("--epochs", type=int, default=None, help="CNN epochs (default: 4; 12 with --hold-out)")
    train.add_argument("--frames-per-sequence", type=int, default=None,
                       help="frames used of each sequence (default: the first 80; 120 evenly spaced with --hold-out)")
    train.add_argument("--holdout", type=float, default=0.2,
                       help="without --hold-out: fraction of frames kept for evaluation")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--work-dir", type=Path, default=Path("train_output"), help="where synthetic data goes")
    train.set_defaults(func=cmd_train_detector)

    soak = sub.add_parser("soak", help="long runs: memory growth and latency drift (core and live graph)")
    soak.add_argument("--out-dir", type=Path, default=Path("soak_output"))
    soak.add_argument("--frames", type=int, default=10_000, help="frames through the core tracker")
    soak.add_argument("--live-frames", type=int, default=0, help="frames through the live graph (0: skip)")
    soak.add_argument("--rate-test", action="store_true",
                      help="also replay 300 frames of 640x480 at 30 FPS with 20 walkers through the live graph")
    _add_domain_option(soak)
    soak.set_defaults(func=lambda a: __import__("cnn_fct_lab.soak", fromlist=["x"]).main_args(a))

    robust = sub.add_parser("robustness", help="faults injected into a bag through the live graph, plus a core "
                                               "soak; writes robustness.md/json")
    robust.add_argument("--out-dir", type=Path, default=Path("robustness_output"))
    robust.add_argument("--soak-frames", type=int, default=10_000, help="frames through the core tracker (0: skip)")
    robust.add_argument("--no-live", action="store_true", help="skip the live fault-bag run")
    _add_domain_option(robust)
    robust.set_defaults(func=lambda a: __import__("cnn_fct_lab.robustness", fromlist=["x"]).main_args(a))

    params = sub.add_parser("params", help="print (or write) the default ROS 2 params file of every node")
    params.add_argument("--out", type=Path, default=None)
    params.set_defaults(func=cmd_params)

    demo = sub.add_parser("demo", help="synth -> track -> eval -> overlay on the default synthetic scene")
    demo.add_argument("--out-dir", type=Path, default=Path("demo_output"))
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--config", type=Path, default=DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None,
                      help="ROS 2 params file for every node")
    demo.add_argument("--detector", default="public", choices=("public", "regions", "hog"),
                      help="detection_node backend without a model file: public relays the scene's own "
                           "detections from the bag (default), regions detects from the Otsu segmentation")
    demo.add_argument("--model", default=None,
                      help="detector model for detection_node instead (.onnx YOLOX, .cfg Darknet, .npz cnn_svm)")
    demo.add_argument("--components", default="kalman,fct,pso,memory",
                      help="tracker components, comma list of kalman,fct,pso,memory")
    _add_domain_option(demo)
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    from .bags import BagError

    try:
        with _progress_switch(args.no_progress):
            return args.func(args)
    except (MotFormatError, ModelLoadError, ValueError, BagError, OSError) as error:
        # OSError: a file that cannot be read or written (permissions, read-only filesystem, disk full).
        print(f"cnn-fct {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cnn-fct {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
