# SPDX-License-Identifier: Apache-2.0
"""What several verbs share: tracker and detector options, ``--domain-id``, SIGTERM as exit, ``--no-progress``.

Also the inputs of a sequence, which an output must not be (:func:`sequence_inputs`).

The verbs turn their arguments into typed values here (:func:`tracker_config`, :func:`detector_config`); the
library functions they call never see an ``argparse`` namespace.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
from pathlib import Path

from ..core import config_io, model_store
from ..core.data.mot import MotSequence
from ..core.detection.detectors import BACKENDS, MODEL_BACKENDS, DetectorConfig
from ..core.tracking.tracker import TrackerConfig
from ..progress import PROGRESS_ENV, progress_enabled

#: The shipped params file (every stage's defaults), where the source tree has one.
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "pipeline.yaml"


def default_config() -> Path | None:
    """Return :data:`DEFAULT_CONFIG` if it exists (a source checkout), else None."""
    return DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None


def add_tracker_options(parser: argparse.ArgumentParser) -> None:
    """Add the options that choose the tracker's parameters and the detections it tracks."""
    parser.add_argument("--config", type=Path, default=None,
                        help="ROS 2 params file; the tracker_node section is used (default: none)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="override one tracker parameter, e.g. --set max_age_seconds=2 (repeatable)")
    parser.add_argument("--components", default=None,
                        help="comma list of kalman,fct,cnn,pso,memory,cmc (default: as configured; kalman only)")
    parser.add_argument("--reid-model", default=None,
                        help="appearance model for the cnn component (default: the store's osnet_x0_25_msmt17): a "
                             "store name, a re-ID .onnx (e.g. OSNet) or a "
                             "train-detector .npz with --set embedding.backend=cnn_svm")
    parser.add_argument("--detector", default="public", choices=BACKENDS,
                        help="detection backend (default: public, the sequence's det/det.txt)")
    parser.add_argument("--model", default=None,
                        help="model file or store name for the model backends (onnx, darknet, cnn_svm*; "
                             "cnn_svm_pretrained: default the store's cnn_svm_pretrained, `make models` trains it)")
    parser.add_argument("--detector-set", action="append", metavar="NAME=VALUE",
                        help="override one detector parameter, e.g. --detector-set score_threshold=0.2")


def tracker_config(args: argparse.Namespace) -> TrackerConfig:
    """Return the tracker config of :func:`add_tracker_options`' options.

    The cnn component with an ``onnx`` re-ID network and no model given anywhere uses the store's
    (:data:`model_store.DEFAULT_REID_MODEL`); one not installed is refused naming the install command.
    ``--reid-model`` without the cnn component is refused (``ValueError``): it would be ignored.
    """
    config = config_io.tracker_config_from(args.config, args.components, args.reid_model, args.set or [])
    if args.reid_model is not None and not config.use_cnn:  # never checked, never used: a mistake, said
        raise ValueError(f"--reid-model {args.reid_model}: the cnn component is off, so no re-ID network runs; "
                         "add cnn to --components (e.g. kalman,fct,cnn,pso,memory) or leave --reid-model out")
    if config.use_cnn and config.embedding.backend == "onnx" and not config.embedding.model_path:
        config = config_io.tracker_config_from(args.config, args.components, model_store.DEFAULT_REID_MODEL,
                                               args.set or [])
    return config


def detector_config(args: argparse.Namespace) -> DetectorConfig:
    """Return the detector config of :func:`add_tracker_options`' options.

    A backend with a store default (:data:`model_store.DEFAULT_DETECTOR_MODELS`: ``cnn_svm_pretrained``) and no model
    given anywhere (``--model``, ``--detector-set model_path=``, the params file) uses the store's. ``--model``
    with a backend that takes none is refused (``ValueError``): it would be ignored.
    """
    model = args.model
    if model is not None and args.detector not in MODEL_BACKENDS:  # never checked, never used: a mistake, said
        raise ValueError(f"--model {model}: detector {args.detector} takes no model; give --detector one of "
                         f"{', '.join(sorted(MODEL_BACKENDS))} or leave --model out")
    overrides = args.detector_set or []
    if model is None and args.detector in model_store.DEFAULT_DETECTOR_MODELS \
            and not any(item.split("=", 1)[0].strip() == "model_path" for item in overrides) \
            and not (args.config and config_io.params_file_values(args.config, DetectorConfig, "detection_node")
                     .get("model_path")):
        model = model_store.DEFAULT_DETECTOR_MODELS[args.detector]
    return config_io.detector_config_from(args.config, args.detector, model, overrides)


def add_domain_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--domain-id`` to a command that starts a node graph."""
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the graph (default: ROS_DOMAIN_ID if set, else a free random one, so "
                             "that concurrent runs never cross-talk); DDS stays on loopback either way")


def add_processes_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--processes auto|one|separate`` (default auto) and ``--one-process``, its ``one`` (:func:`one_process`)."""
    from ..graph_processes import AUTO_ONE_PROCESS_CORES, PLACEMENTS

    parser.add_argument("--processes", choices=PLACEMENTS, default="auto",
                        help="where the stages run: one process (pipeline_process, handing over in memory), a process "
                             f"per node (separate), or auto (default): one on at most {AUTO_ONE_PROCESS_CORES} cores, "
                             "as pipeline.launch.py's one_process:=auto")
    parser.add_argument("--one-process", action="store_true", help="the same as --processes one")


def one_process(args: argparse.Namespace, elsewhere: bool = False) -> bool:
    """Tell whether :func:`add_processes_option`'s options run the stages in one process (ValueError: both asked).

    ``elsewhere``: the processes run on hosts of their own (``cnn-fct-lab graph --hosts``), which place a process
    per node: ``auto`` keeps that, ``one`` is the caller's to place or refuse.
    """
    from ..graph_processes import one_process_for

    if args.one_process and args.processes == "separate":
        raise ValueError("--one-process and --processes separate ask for both placements: give one")
    if args.one_process:
        return True
    return False if elsewhere and args.processes == "auto" else one_process_for(args.processes)


def sequence_inputs(sequence: MotSequence) -> list[Path]:
    """Return the files and folders a command reads from a sequence (an output must be none of them)."""
    return [sequence.root / "seqinfo.ini", sequence.det_path, sequence.gt_path, sequence.image_dir,
            sequence.video_path]


@contextlib.contextmanager
def terminate_as_exit():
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
def progress_switch(off: bool):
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
