# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct demo``: synth -> mot2bag -> the live node graph (separate processes over DDS) -> eval -> overlay.

By default detection_node runs the package's own CNN + SVM (backend :data:`DEMO_BACKEND`, the store's
``cnn_svm_synthetic``), trained on synthetic scenes of other seeds than the demo's on the first run and cached in the
model store; ``--detector public`` replays the scene's own detections instead.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import tempfile
import time
from pathlib import Path

from ...core import model_store
from ...core.data.mot import MotSequence
from ...core.data.synth import SynthConfig, generate
from ...core.tracking.components import components_overrides
from ...progress import progress
from ..options import add_domain_option, add_processes_option, default_config, one_process, terminate_as_exit
from .overlay import tracks_by_frame

LOGGER = logging.getLogger(__name__)

HELP = "synth -> track -> eval -> overlay on the default synthetic scene"
#: The store model the demo detects with (trained on its first run), and the backend that runs it.
DEMO_MODEL = "cnn_svm_synthetic"
DEMO_BACKEND = "cnn_svm_dense"
#: What the demo's last lines suggest next.
NEXT_STEPS = (
    "next: install the known networks and train the deployable CNN + SVM: make models (or cnn-fct models install "
    "--from DIR|URL)",
    "next: track a real sequence or bag: cnn-fct mot2bag SEQ BAG && cnn-fct graph BAG --out tracks.txt --fps 25 "
    "(or ros2 launch cnn_fct_tracker pipeline.launch.py bag:=BAG)",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out-dir", type=Path, default=Path("demo_output"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", type=Path, default=default_config(), help="ROS 2 params file for every node")
    parser.add_argument("--detector", default="cnn_svm", choices=("cnn_svm", "public", "regions", "hog"),
                        help="what detection_node runs without --model: cnn_svm, the package's CNN + SVM trained on "
                             "synthetic scenes of other seeds (default; trained into the model store on the first "
                             "run, about 1.5 minutes), public relays the scene's own detections from the bag, regions "
                             "detects from the Otsu segmentation")
    parser.add_argument("--model", default=None,
                        help="detector model for detection_node instead: a store name (yolox_nano, yolo_fastest) or a "
                             "file (.onnx YOLOX, .cfg Darknet, .npz cnn_svm)")
    add_processes_option(parser)
    parser.add_argument("--components", default="kalman,fct,pso,memory",
                        help="tracker components, comma list of kalman,fct,pso,memory")
    add_domain_option(parser)


def demo_detector_model() -> Path:
    """Return the store's :data:`DEMO_MODEL`, training it there first if it is missing.

    Raises
    ------
    ValueError
        The store cannot be written, or torch (the training tier) is not installed: naming what to do.
    """
    path = model_store.trained_path(DEMO_MODEL)
    if path.is_file():
        return path
    if importlib.util.find_spec("torch") is None:  # the training tier, not the runtime's
        raise ValueError(f"the demo's CNN + SVM ({path}) is not trained yet and training needs torch: pip install -r "
                         "requirements/training.txt (make setup does), or run the demo with --detector public")
    from ...core.training.synthetic_detector import train_synthetic_detector

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"model store {path.parent}: cannot be created ({error.strerror}); set "
                         f"{model_store.STORE_ENV} to a writable folder") from error
    LOGGER.info("training the demo's CNN + SVM on synthetic scenes (once; cached at %s)", path)
    with progress(None, "demo: training the CNN + SVM on synthetic scenes", unit="step") as bar:
        with tempfile.TemporaryDirectory(prefix="cnn-fct-demo-training-") as work:
            train_synthetic_detector(path, Path(work), on_step=bar.update_to)
    return path


def demo_detector_threads(cores: int | None = None) -> int:
    """Return the sessions the demo's detector shares its pyramid levels among: 2 with 2 cores or more, else 1.

    The demo at 25 FPS leaves a core idle half the time; two single-thread sessions side by side cut the
    detector's time a frame without spin-waiting (docs/realtime.md, "The demo's detector").
    """
    cores = (os.cpu_count() or 1) if cores is None else cores
    return 2 if cores >= 2 else 1


def person_heights_parameters() -> tuple[str, str]:
    """``min_object_height``, ``max_object_height`` of the demo's detector: the synthetic scene's people heights.

    :func:`~...core.data.synth.person_heights` of the scene's design (the same for every seed), as parameter text.
    """
    from ...core.data.synth import person_heights

    return tuple(repr(round(float(value), 6)) for value in person_heights(SynthConfig()))  # "0.0", not "0"


def detection_parameters(detector: str, model: str | None) -> dict[str, str]:
    """Return the detection_node parameters of ``--detector`` / ``--model`` (the backend from the model's suffix).

    ``cnn_svm`` without ``--model`` is :data:`DEMO_BACKEND` on the store's :data:`DEMO_MODEL` (trained if missing),
    searching only the people heights the synthetic scene can have (:func:`~...core.data.synth.person_heights`:
    the pyramid's two finest levels, three quarters of its cost, find people smaller than any it draws).
    """
    if not model and detector == "cnn_svm":
        from ...core.training.synthetic_detector import DEMO_DETECTOR_OVERRIDES

        smallest, largest = person_heights_parameters()
        return {"backend": DEMO_BACKEND, "model_path": str(demo_detector_model()),  # the first run trains it
                "threads": str(demo_detector_threads()), "min_object_height": smallest, "max_object_height": largest,
                **DEMO_DETECTOR_OVERRIDES}
    if not model:
        return {"backend": detector}
    if model_store.is_model_name(model) and not Path(model).exists():  # a store name: its file says the backend
        model = str(model_store.resolve_model(model))  # not installed: FileNotFoundError naming the command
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
        check_output_dir,
        claim_output_dir,
        latency_summary,
        remove_earlier_output,
        ros_environment,
        run_graph,
    )

    in_one_process = one_process(args)  # both placements asked: refused before anything is written
    check_output_dir(Path(args.out_dir), "demo")  # a folder of someone else's: refused before the training
    started = time.perf_counter()
    trained = not args.model and args.detector == "cnn_svm" and not model_store.trained_path(DEMO_MODEL).is_file()
    detection = detection_parameters(args.detector, args.model)  # a bad --model fails before anything is written
    training_seconds = round(time.perf_counter() - started, 1) if trained else None
    # A folder this command did not write is refused whole; in its own, it replaces its earlier outputs.
    out = claim_output_dir(Path(args.out_dir), "demo")
    env = ros_environment(args.domain_id)
    root = generate(SynthConfig(seed=args.seed), out / "data")
    sequence = MotSequence(root)
    bag = out / "bag"
    if bag.exists() or bag.is_symlink():
        remove_earlier_output(bag, out, "demo")
    mot2bag(root, bag, BagOptions(start_time=1.0))
    result_path = out / "results" / f"{sequence.name}.txt"
    player_log, tracker_report = out / "player_publish_times.json", out / "tracker_report.json"
    detector_report = out / "detector_report.json"
    node_parameters = {"bag_player": {"publish_log_path": str(player_log)},
                       "tracker_node": {"report_path": str(tracker_report)},
                       "detection_node": {**detection, "report_path": str(detector_report)}}
    components = components_overrides(args.components)
    node_parameters["tracker_node"].update(dict(c.split("=", 1) for c in components))
    config = GraphConfig(bag_path=bag, output_path=result_path, params_file=args.config,
                         frame_rate=sequence.info.frame_rate, start_time=1.0, log_dir=out / "logs",
                         node_parameters=node_parameters,
                         one_process=in_one_process)
    result_path.parent.mkdir(exist_ok=True)
    with terminate_as_exit():
        run_graph(config, env, timeout=300)  # every frame answered, or an error naming what was not
    evaluation = evaluate([root], [result_path])
    write_evaluation(evaluation, out / "metrics.json", out / "metrics.md")
    by_frame = tracks_by_frame(result_path)
    video = write_overlay_video(out / "overlay.mp4", sequence.frames(), by_frame, sequence.info.frame_rate)
    latency = latency_summary(player_log, tracker_report, config.image_topic, detector_report)
    print(evaluation.to_markdown(), end="")
    print(json.dumps({
        "sequence": str(root), "bag": str(bag), "tracks": str(result_path),
        "metrics_json": str(out / "metrics.json"), "metrics_markdown": str(out / "metrics.md"),
        "overlay_video": str(video), "node_logs": str(out / "logs"),
        "detector": {"backend": detection["backend"], "model": detection.get("model_path"),
                     "trained_this_run_seconds": training_seconds},
        "processes": "one" if config.one_process else "separate", "live_graph": latency,
        "seconds": round(time.perf_counter() - started, 1)}, indent=2))
    print("\n".join(NEXT_STEPS))
    return 0
