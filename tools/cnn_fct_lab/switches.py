# SPDX-License-Identifier: Apache-2.0
"""What each identity switch of a result is: a take-over, a new track, or a return to an older one.

The matching is CLEAR-MOT's (what TrackEval's IDSW counts): per frame, ground truth and tracks are paired
one to one at IoU >= 0.5, a pair that continues last frame's match preferred; a person matched to another
track than last time is a switch. Each switch gets a kind:

``take-over``  the new track was following another person (a swap or a grab, typically in a crossing)
``new track``  the new track never followed anyone before (the person's track was lost and a new one born)
``return``     the new track followed this same person before (two tracks alternating on one person)

and whether it is undone: the person is back on the track it left within ``undo_frames`` frames. The counts
are an analysis, not a metric: ties broken differently from TrackEval's can move a switch by a frame.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy

KINDS = ("take-over", "new track", "return")


@dataclass(frozen=True)
class SwitchEvent:
    """One identity switch: at ``frame`` person ``gt_id`` went from track ``from_track`` to ``to_track``.

    Attributes
    ----------
    kind : one of :data:`KINDS`
    from_track_alive : whether ``from_track`` was in the frame's output (so the switch was not forced by a loss)
    undone : whether the person was back on ``from_track`` within the ``undo_frames`` frames after
    """

    frame: int
    gt_id: int
    from_track: int
    to_track: int
    kind: str
    from_track_alive: bool
    undone: bool = False


def switch_events(gt_frames: np.ndarray, gt_ids: np.ndarray, gt_boxes_tlwh: np.ndarray, track_frames: np.ndarray,
                  track_ids: np.ndarray, track_boxes_tlwh: np.ndarray, iou_threshold: float = 0.5,
                  undo_frames: int = 3) -> list[SwitchEvent]:
    """Return the identity switches of one sequence, in frame order.

    Parameters
    ----------
    gt_frames, gt_ids : (G,) ints; gt_boxes_tlwh : (G, 4) — the ground truth rows that count
    track_frames, track_ids : (T,) ints; track_boxes_tlwh : (T, 4) — the result rows
    iou_threshold : a pair matches at IoU >= this
    undo_frames : how many frames after a switch its reversal counts as undoing it, >= 1
    """
    if undo_frames < 1:
        raise ValueError(f"switch_events: undo_frames must be >= 1, got {undo_frames}")
    last: dict[int, int] = {}  # person -> the track it was last matched to
    followed: dict[int, set[int]] = {}  # track -> every person it was matched to
    events: list[SwitchEvent] = []
    frames = np.union1d(np.unique(gt_frames), np.unique(track_frames))
    for frame in frames.astype(int):
        in_gt, in_tracks = gt_frames == frame, track_frames == frame
        people, tracks = gt_ids[in_gt].astype(int), track_ids[in_tracks].astype(int)
        if not len(people) or not len(tracks):
            continue
        iou = iou_matrix(tlwh_to_xyxy(gt_boxes_tlwh[in_gt]), tlwh_to_xyxy(track_boxes_tlwh[in_tracks]))
        cost = 1.0 - iou
        index = {t: j for j, t in enumerate(tracks)}
        for i, person in enumerate(people):  # a match that continues last frame's wins over any other
            j = index.get(last.get(person, -1))
            if j is not None and iou[i, j] >= iou_threshold:
                cost[i, j] -= 10.0
        for i, j in zip(*linear_sum_assignment(cost)):
            if iou[i, j] < iou_threshold:
                continue
            person, track = people[i], tracks[j]
            before = last.get(person)
            if before is not None and before != track:
                seen = followed.get(track, set())
                kind = "return" if person in seen else "take-over" if seen else "new track"
                events.append(SwitchEvent(int(frame), int(person), int(before), int(track), kind, before in index))
            last[person] = track
            followed.setdefault(track, set()).add(person)
    return [_with_undone(event, events, undo_frames) for event in events]


def _with_undone(event: SwitchEvent, events: list[SwitchEvent], undo_frames: int) -> SwitchEvent:
    undone = any(later.gt_id == event.gt_id and later.to_track == event.from_track
                 and event.frame < later.frame <= event.frame + undo_frames for later in events)
    return SwitchEvent(**{**event.__dict__, "undone": undone})


def summary(events: list[SwitchEvent]) -> dict[str, int]:
    """Return the counts: ``switches``, each of :data:`KINDS`, ``undone`` and ``from_track_alive``."""
    kinds = Counter(event.kind for event in events)
    return {"switches": len(events), **{kind: kinds.get(kind, 0) for kind in KINDS},
            "undone": sum(event.undone for event in events),
            "from_track_alive": sum(event.from_track_alive for event in events)}


def sequence_switches(sequence_dir, result_file, iou_threshold: float = 0.5, undo_frames: int = 3
                      ) -> list[SwitchEvent]:
    """Return :func:`switch_events` of a MOTChallenge result file against its sequence's ground truth."""
    from cnn_fct_tracker.core.data.mot import MotSequence, load_results

    sequence = MotSequence(sequence_dir)
    gt = sequence.ground_truth()
    frames, ids, boxes, _ = load_results(result_file, max_frame=sequence.info.length)  # as eval reads it
    counted = gt.consider
    return switch_events(gt.frames[counted], gt.ids[counted], gt.boxes_tlwh[counted], frames, ids, boxes,
                         iou_threshold, undo_frames)
