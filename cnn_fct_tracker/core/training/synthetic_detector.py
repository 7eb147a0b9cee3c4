# SPDX-License-Identifier: Apache-2.0
"""The demo's CNN + SVM: the dense detector (backend ``cnn_svm_dense``) trained on synthetic scenes alone.

A fresh machine has no labelled data and no model store; :func:`train_synthetic_detector` renders a few
synthetic scenes (:mod:`..data.synth`) of seeds other than the demo's (0) and trains the dense
detector on them, in about a minute on one core. The settings are :data:`SYNTHETIC_TRAINING` (measured on
the demo scene and on held-out seeds, docs/benchmark_report.md); run the model with
:data:`DEMO_DETECTOR_OVERRIDES` (the NMS it was calibrated at).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

from ..model_files import check_npz_output
from .detector_training import DenseTrainingConfig, dense_training_steps, train_dense
from .hold_out import load_frames

#: The synthetic seed ``make demo`` tracks: never a training seed.
DEMO_SEED = 0
#: Seeds of the training scenes.
TRAINING_SEEDS = (1, 2, 3, 4, 5, 6, 9, 10)
#: People at least this visible are positives; the less visible are neither positives nor background.
POSITIVE_MIN_VISIBILITY = 0.6
#: The training settings of :func:`train_synthetic_detector`.
#: Many scenes of few frames each (the backgrounds and people's colours vary by seed), colour-augmented
#: crops, a box head trained with the CNN, Platt at the NMS the detector runs with: each measured to help.
SYNTHETIC_TRAINING = DenseTrainingConfig(frames_per_sequence=20, epochs=20, finetune_epochs=3, mining_rounds=2,
                                         channels=(16, 32, 48, 64), box_loss_weight=2.0, calibration_nms_iou=0.3,
                                         colour_augment=True)
#: DetectorConfig fields to run the model with (``--detector-set KEY=VALUE`` / node parameters). NMS 0.4 (the
#: Platt fit's is 0.3): demo scene HOTA 51.1 against 49.9 at 0.3 (the default 0.6 leaves duplicates on people).
DEMO_DETECTOR_OVERRIDES = {"nms_iou": "0.4"}


def synthetic_frames(sequence, limit: int, min_visibility: float = POSITIVE_MIN_VISIBILITY) -> list[tuple]:
    """``(image, gt (G, 4), ignore (I, 4))`` of at most ``limit`` evenly spaced frames of a labelled sequence.

    ``gt``: the people at least ``min_visibility`` visible (positives); ``ignore``: the others.
    """
    return load_frames(sequence, limit, min_visibility, with_ignored=True)


def train_synthetic_detector(out: Path, work_dir: Path, seeds: tuple[int, ...] = TRAINING_SEEDS,
                             on_step: Callable[[int, int], None] | None = None,
                             config: DenseTrainingConfig = SYNTHETIC_TRAINING,
                             synth_overrides: dict | None = None) -> dict:
    """Render the synthetic scenes of ``seeds`` into ``work_dir``, train the dense detector on them, write ``out``.

    Parameters
    ----------
    out : the ``.npz`` model, written atomically
    work_dir : folder of the rendered training scenes (``seed-N/SYNTH-01``; a scene already there is reused)
    seeds : synthetic seeds to train on; never :data:`DEMO_SEED`
    on_step : called after each training step with (steps done, steps in all)
    config : the training settings (:data:`SYNTHETIC_TRAINING`)
    synth_overrides : extra :class:`~..data.synth.SynthConfig` fields of the training scenes (tests: fewer frames)

    Returns
    -------
    dict: ``model``, ``seeds``, ``seconds`` (rendering, training), ``windows``, ``positives``,
    ``mined_negatives``, ``platt``, ``settings`` (the training config), ``detector_overrides``
    """
    from ..data.mot import MotSequence
    from ..data.synth import SynthConfig, generate

    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_synthetic_detector: seeds is empty")
    if DEMO_SEED in seeds:
        raise ValueError(f"train_synthetic_detector: seed {DEMO_SEED} is the demo's scene; train on other seeds")
    out = check_npz_output(out)
    work_dir = Path(work_dir)
    started = time.monotonic()
    frames = []
    for seed in seeds:
        scene = SynthConfig(seed=seed, **(synth_overrides or {}))
        root = work_dir / f"seed-{seed}"
        if not _rendered(root / scene.name, scene):
            generate(scene, root)
        frames += synthetic_frames(MotSequence(root / scene.name), config.frames_per_sequence)
    rendered = time.monotonic()
    metadata = {"trained_on": [f"synthetic seed {s}" for s in seeds], "synthetic_seeds": list(seeds),
                "positive_min_visibility": POSITIVE_MIN_VISIBILITY, "held_out": [f"synthetic seed {DEMO_SEED}"]}
    model = train_dense(frames, config, metadata, on_step=on_step)
    trained = time.monotonic()
    path = model.save(out)
    return {"model": str(path), "seeds": list(seeds), "frames": len(frames),
            "seconds": {"render": round(rendered - started, 1), "train": round(trained - rendered, 1)},
            "windows": model.metadata["windows"], "positives": model.metadata["positives"],
            "mined_negatives": model.metadata["mined_negatives"], "platt": [round(float(v), 4) for v in model.platt],
            "steps": dense_training_steps(config), "settings": dataclasses.asdict(config),
            "positive_min_visibility": POSITIVE_MIN_VISIBILITY, "detector_overrides": dict(DEMO_DETECTOR_OVERRIDES)}


def _rendered(root: Path, scene) -> bool:
    """Tell whether ``root`` holds the whole scene ``scene`` (its images and ground truth)."""
    images = root / "img1"
    return (root / "gt" / "gt.txt").is_file() and images.is_dir() \
        and sum(1 for _ in images.glob("*.jpg")) >= scene.num_frames


__all__ = ["DEMO_DETECTOR_OVERRIDES", "DEMO_SEED", "SYNTHETIC_TRAINING", "TRAINING_SEEDS",
           "synthetic_frames", "train_synthetic_detector"]
