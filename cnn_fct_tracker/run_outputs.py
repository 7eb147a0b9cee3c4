# SPDX-License-Identifier: Apache-2.0
"""Output folders of the commands that write several files (``demo``, the lab's runs), and a graph run's latency.

A command claims its folder with a marker file (:func:`claim_output_dir`); only then may a later run of it replace
what it wrote there (:func:`remove_earlier_output`); a folder someone else filled is refused, nothing in it touched.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np


def umask() -> int:
    """Return the process's file-mode creation mask (without changing it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def claim_output_dir(path: Path, command: str, program: str = "cnn-fct") -> Path:
    """Make ``path`` the output folder of ``PROGRAM COMMAND``, refusing a non-empty folder it did not write.

    The command leaves a marker file ``.cnn-fct-COMMAND`` in the folder; a later run of the same command
    may then replace what is in it (its own earlier outputs). A folder that is not empty and has no marker
    is someone else's: refused, nothing in it touched. ``program`` only names the command in messages
    (``cnn-fct-lab``, a benchmark script); the marker is the command's alone.

    Raises
    ------
    ValueError
        Naming the folder and why (not a folder, or not empty without the marker).
    """
    path = check_output_dir(path, command, program)
    marker = path / f".cnn-fct-{command}"
    path.mkdir(parents=True, exist_ok=True)
    if not marker.is_file():
        marker.write_text(f"written by {program} {command}; a later run of it may replace this folder's contents\n")
    return path


def check_output_dir(path: Path, command: str, program: str = "cnn-fct") -> Path:
    """Refuse what :func:`claim_output_dir` refuses, changing nothing: for a check before long work (training)."""
    path = Path(path)
    marker = path / f".cnn-fct-{command}"
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise ValueError(f"--out-dir {path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not marker.is_file():
        raise ValueError(f"--out-dir {path}: folder is not empty and was not written by {program} {command} "
                         f"(no {marker.name} in it); nothing was changed, choose an empty or new folder")
    return path


def remove_earlier_output(path: Path, folder: Path, command: str) -> None:
    """Delete ``path``, an earlier output of ``command`` inside its claimed ``folder`` (see :func:`claim_output_dir`).

    Only a path inside a folder that carries the command's marker is ever deleted, and never through a symlink.
    """
    path, folder = Path(path), Path(folder)
    if not (folder / f".cnn-fct-{command}").is_file() or path.parent.resolve() != folder.resolve():
        raise ValueError(f"{path}: not an output of cnn-fct {command} in {folder}; not deleting it")
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def latency_summary(player_log: Path, tracker_report: Path, image_topic: str,
                    detector_report: Path | None = None) -> dict:
    """Median and p95 of frame-in (player publishes the image) to tracks-published latency, in ms.

    With ``detector_report`` (detection_node's ``report_path``) also the image-to-detections latency and the
    detector's processing per frame, so that the two stages' shares of the latency can be told apart. A paced
    player's holds (``replay_holds``, ``replay_held_s``: images that waited for the graph to catch up, so the
    replay ran slower than the bag) are reported too; latency counts from each image's actual publication.
    """
    log = json.loads(player_log.read_text())
    published = {int(k): v for k, v in log.get(image_topic, {}).items()}
    report = json.loads(tracker_report.read_text())
    latencies = [(wall - published[stamp]) / 1e6 for stamp, wall, _ in report["frames"] if stamp in published]
    processing = [ms for _, _, ms in report["frames"]]
    if not latencies:
        raise ValueError(f"no frame of {tracker_report} matches a published image in {player_log}")
    summary = {"frames_published": len(published), "tracks_messages": len(report["frames"]),
               "latency_ms_median": round(float(np.median(latencies)), 2),
               "latency_ms_p95": round(float(np.percentile(latencies, 95)), 2),
               "tracker_processing_ms_median": round(float(np.median(processing)), 3),
               "tracker_processing_ms_p95": round(float(np.percentile(processing, 95)), 3)}
    frames = json.loads(detector_report.read_text()).get("frames", []) if detector_report is not None else []
    detected = [(wall - published[stamp]) / 1e6 for stamp, wall, _ in frames if stamp in published]
    if detected:
        summary.update({"detections_latency_ms_median": round(float(np.median(detected)), 2),
                        "detections_latency_ms_p95": round(float(np.percentile(detected, 95)), 2),
                        "detector_processing_ms_median": round(float(np.median([f[2] for f in frames])), 3),
                        "detector_processing_ms_p95": round(float(np.percentile([f[2] for f in frames], 95)), 3)})
    if "pacing" in log:
        summary.update(replay_holds=log["pacing"]["holds"], replay_held_s=log["pacing"]["held_s"])
    return {**summary, "counters": report["counters"]}
