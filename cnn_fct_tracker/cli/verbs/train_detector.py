# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct train-detector``: train a CNN + SVM detector into one .npz model, report its quality.

Without ``--hold-out``: the windowed ``cnn_svm`` detector on the given (or synthetic) sequences, scored on frames
it never saw. With ``--hold-out SEQ``: the dense detector (or, with ``--network``, the SVM on a pretrained YOLOX's
features) on every labelled sequence but SEQ, scored on SEQ.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path

from ...core.data.mot import MotSequence, check_output
from ...core.data.synth import SynthConfig, generate
from ...progress import progress
from ..options import sequence_inputs

HELP = "train the CNN + SVM detector; writes one .npz model"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequences", type=Path, nargs="*",
                        help="MOTChallenge sequences (default: synthetic; with --hold-out: added to those of --shared)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--hold-out", default=None, metavar="SEQ",
                        help="train the dense detector (backend cnn_svm_dense) on every labelled sequence but SEQ "
                             "(a name such as PETS09-S2L1, or MOT17 for all MOT17 ones) and score it on SEQ")
    parser.add_argument("--network", type=Path, default=None, metavar="NET.onnx",
                        help="with --hold-out: train backend cnn_svm_pretrained instead, a linear SVM on the hidden "
                             "features of this pretrained YOLOX network (e.g. ../shared/models/yolox_nano.onnx; the "
                             "model file holds a copy of it)")
    parser.add_argument("--all", action="store_true",
                        help="with --network (a path or a store name such as yolox_nano): the deployable "
                             "cnn_svm_pretrained, trained on every labelled sequence given (default: all of --shared), "
                             "its Platt scaling fitted on out-of-fold margins pooled across --folds; nothing held out")
    parser.add_argument("--folds", choices=("sequence", "dataset"), default=None,
                        help="with --all: leave one sequence out (default) or one dataset out (MOT17's together)")
    parser.add_argument("--shared", default=os.environ.get("CNN_FCT_SHARED", "../shared"),
                        help="where the labelled sequences are found for --hold-out (data/mot15, data/mot17)")
    parser.add_argument("--box-fusion-iou", type=float, default=None, metavar="IOU",
                        help="with --all: each kept box moved to the network-score-weighted mean of the candidates at "
                             "IoU >= this with it, calibrated after it (the model records it; default 0: not moved; "
                             "measured, not the recipe: docs/benchmark_report.md)")
    parser.add_argument("--eval-frames", type=int, default=None, help="with --hold-out: score only the first frames")
    parser.add_argument("--mining-rounds", type=int, default=2, help="with --hold-out: hard-negative mining rounds")
    parser.add_argument("--threads", type=int, default=1,
                        help="with --hold-out: torch threads (onnxruntime threads with --network)")
    parser.add_argument("--epochs", type=int, default=None, help="CNN epochs (default: 4; 12 with --hold-out)")
    parser.add_argument("--frames-per-sequence", type=int, default=None,
                        help="frames used of each sequence (default: the first 80; 120 evenly spaced with --hold-out)")
    parser.add_argument("--holdout", type=float, default=0.2,
                        help="without --hold-out: fraction of frames kept for evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work-dir", type=Path, default=Path("train_output"), help="where synthetic data goes")


#: Integer option -> its bounds (both included).
NUMERIC_OPTIONS = {"--epochs": (1, 10_000), "--frames-per-sequence": (1, 100_000), "--mining-rounds": (0, 100),
                   "--threads": (1, 8), "--eval-frames": (1, 10_000_000), "--seed": (0, 2 ** 32 - 1)}


def check_options(args: argparse.Namespace) -> None:
    """Refuse a numeric option out of its bounds, naming it, before anything is read, generated or trained.

    The bounds are those of the training configs (``DenseTrainingConfig``, ``PretrainedSvmTrainingConfig``: at most
    8 threads); ``--holdout`` is a fraction in [0, 1); ``--seed`` seeds numpy, torch and scikit-learn (32 bits).
    """
    for option, (low, high) in NUMERIC_OPTIONS.items():
        value = getattr(args, option[2:].replace("-", "_"))
        if value is not None and not low <= value <= high:
            raise ValueError(f"{option} must be an integer in [{low}, {high}], got {value}")
    if not 0.0 <= args.holdout < 1.0:  # NaN too
        raise ValueError(f"--holdout must be a fraction in [0, 1), got {args.holdout}")
    if args.box_fusion_iou is not None and not 0.0 <= args.box_fusion_iou < 1.0:
        raise ValueError(f"--box-fusion-iou must be an IoU in [0, 1), got {args.box_fusion_iou}")


def run(args: argparse.Namespace) -> int:
    """Train a CNN + SVM detector; report its quality on frames (or, with --hold-out, a sequence) it never saw."""
    from ...core.training import detector_training as cnn_svm

    check_options(args)
    given = [MotSequence(p) for p in args.sequences]
    check_output(args.out, [path for s in given for path in sequence_inputs(s)])
    if args.all or args.folds is not None:
        return _train_deployable(args, given)
    if args.box_fusion_iou is not None:
        raise ValueError("--box-fusion-iou: only with --all (the deployable model's network-ranked NMS)")
    if args.network is not None and args.hold_out is None:
        raise ValueError("--network: trains the cnn_svm_pretrained detector, which needs --hold-out SEQ or --all")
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
    from ...core.training import pretrained_svm_training as training

    defaults = training.PretrainedSvmTrainingConfig()
    config = training.PretrainedSvmTrainingConfig(
        frames_per_sequence=defaults.frames_per_sequence if args.frames_per_sequence is None
        else args.frames_per_sequence, seed=args.seed, threads=args.threads)
    with progress(None, f"train-detector --hold-out {args.hold_out} --network", unit="step") as bar:
        report = training.train_cross_dataset(paths, args.hold_out, args.network, args.out, config,
                                              eval_frames=args.eval_frames, on_step=bar.update_to)
    print(json.dumps(report, indent=2))
    return 0


def _train_deployable(args: argparse.Namespace, given: list[MotSequence]) -> int:
    """``train-detector --network NET --all``: the SVM on every labelled sequence given, Platt out of fold."""
    from ...core.tracking.tracker_config import TrackerConfig
    from ...core.training import deployable_svm
    from ...core.training.hold_out import labelled_sequences

    if not args.all:
        raise ValueError("--folds: only with --all (the hold-out mode calibrates on its training datasets)")
    if args.hold_out is not None:
        raise ValueError("--all and --hold-out: --all trains on every sequence, --hold-out on all but one; give one")
    if args.network is None:
        raise ValueError("--all: trains the deployable cnn_svm_pretrained, which needs --network NET.onnx "
                         "(a path or a store name such as yolox_nano)")
    for option in ("--eval-frames", "--epochs"):
        if getattr(args, option[2:].replace("-", "_")) is not None:
            raise ValueError(f"{option}: not used with --all (out-of-fold scores are reported for every sequence)")
    paths = [Path(s.root) for s in given] or (labelled_sequences(args.shared) if args.shared else [])
    if not paths:
        raise ValueError(f"--all: no labelled sequences found under --shared {args.shared} and none given")
    defaults = deployable_svm.DEPLOYABLE_CONFIG
    config = dataclasses.replace(
        defaults, frames_per_sequence=defaults.frames_per_sequence if args.frames_per_sequence is None
        else args.frames_per_sequence, seed=args.seed, threads=args.threads,
        box_fusion_iou=defaults.box_fusion_iou if args.box_fusion_iou is None else args.box_fusion_iou)
    with progress(None, "train-detector --all --network", unit="step") as bar:
        report = deployable_svm.train_deployable(paths, args.network, args.out, config, args.folds or "sequence",
                                                 deployable_svm.tracker_thresholds(TrackerConfig()), bar.update_to)
    print(json.dumps(report, indent=2))
    return 0
