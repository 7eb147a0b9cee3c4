# SPDX-License-Identifier: Apache-2.0
"""The swap guard (issue 23 §4): a one-frame exchange of two tracks' people is undone unless appearance agrees."""

import numpy as np
import pytest

from cnn_fct_tracker.core.appearance.embedding import normalise_rows
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.stages import default_passes
from cnn_fct_tracker.core.tracking.swap_guard_stage import SwapGuardConfig, SwapGuardStage, swapped_pairs
from cnn_fct_tracker.core.tracking.track_table import TrackState
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from test.test_stages import frame_of, table_of

#: Person A wears a red cap, person B a blue one (BGR); boxes are 40 x 100 px, B one cap lower in the image.
CAPS = ((0, 0, 255), (255, 0, 0))
CAP = 12  # px: the cap is the top-centre 12 x 12 of a box


class CapEmbedder:
    """A stand-in re-ID network: a crop's feature is the mean colour of its cap (the top-centre patch)."""

    def embed(self, image_bgr, boxes_tlwh):
        caps = [image_bgr[int(y):int(y) + CAP, int(x + w / 2) - CAP // 2:int(x + w / 2) + CAP // 2].reshape(-1, 3)
                for x, y, w, h in np.asarray(boxes_tlwh, float)]
        return normalise_rows(np.array([cap.mean(axis=0) if len(cap) else np.zeros(3) for cap in caps]))


def walk(config, speed, stop_at=None, frames=16, images=False):
    """Walk A and B toward each other at ``speed`` px a frame; they stop ``stop_at`` px apart (None: they cross).

    Returns the track IDs of A and of B in each frame (None where the person has no output), and the stats.
    """
    tracker = Tracker(config, embedder=CapEmbedder() if images else None)
    xa, xb, ids = 0.0, 420.0, []
    for _ in range(frames):
        boxes = np.array([[xa, 100, 40, 100], [xb, 100 + CAP, 40, 100]])
        image = None
        if images:
            image = np.full((300, 600, 3), 128, np.uint8)
            for (x, y, w, _), colour in zip(boxes, CAPS):
                image[int(y):int(y) + CAP, int(x + w / 2) - CAP // 2:int(x + w / 2) + CAP // 2] = colour
        out = tracker.update(Detections.from_tlwh(boxes, np.full(2, 0.9)), image=image)
        found = out.boxes_tlwh[:, :2]
        ids.append(tuple(int(out.track_ids[np.abs(found - box[:2]).sum(axis=1).argmin()]) if len(found) else None
                         for box in boxes))
        if stop_at is None or xb - xa > stop_at:
            xa, xb = xa + speed, xb - speed
    return ids, tracker.stats


DETECTIONS_ONLY = dict(min_hits=1)


def test_a_pair_stopping_side_by_side_keeps_its_identities_only_with_the_guard():
    # 20 px a frame toward each other, then they stop 20 px apart: the velocities carry both predictions
    # onto the other's box, and the pass hands each track the other person.
    without, stats = walk(TrackerConfig(**DETECTIONS_ONLY), 20, stop_at=20)
    assert without[10] == (1, 2) and without[11] == (2, 1) and stats["swaps_undone"] == 0
    guarded, stats = walk(TrackerConfig(**DETECTIONS_ONLY, use_swap_guard=True), 20, stop_at=20)
    assert set(guarded) == {(1, 2)} and stats["swaps_undone"] >= 1


def test_a_crossing_at_walking_speed_is_not_blocked():
    # 4 px a frame (0.04 box heights): the people really change sides, and both tracks follow them.
    plain, _ = walk(TrackerConfig(**DETECTIONS_ONLY), 4, frames=70)
    guarded, stats = walk(TrackerConfig(**DETECTIONS_ONLY, use_swap_guard=True), 4, frames=70)
    assert guarded == plain and set(guarded) == {(1, 2)} and stats["swaps_undone"] == 0


def test_a_fast_real_exchange_stands_when_the_features_agree():
    # 20 px a frame and crossing: in one frame A and B change sides. With a margin this small the last boxes
    # alone take that for a swap and undo it; the CNN features see that the people really did change places.
    config = dict(DETECTIONS_ONLY, use_swap_guard=True, swap_guard=SwapGuardConfig(margin=0.1))
    plain, _ = walk(TrackerConfig(**DETECTIONS_ONLY), 20)
    assert set(plain) == {(1, 2)}  # the motion model alone follows them
    blind, stats = walk(TrackerConfig(**config), 20)
    assert (2, 1) in blind and stats["swaps_undone"] >= 1
    seeing, stats = walk(TrackerConfig(**config, use_cnn=True), 20, images=True)
    assert set(seeing) == {(1, 2)} and stats["swaps_kept"] >= 1 and stats["swaps_undone"] == 0


def test_swapped_pairs_takes_out_nothing_but_exchanges_and_each_position_once():
    last = np.array([[0, 0, 40, 100], [20, 0, 40, 100], [300, 0, 40, 100]], float)
    exchanged = last[[1, 0, 2]]
    assert swapped_pairs(last, exchanged, 0.3, 0.2).tolist() == [[0, 1]]
    assert swapped_pairs(last, last, 0.3, 0.2).shape == (0, 2)
    assert swapped_pairs(last, exchanged, 0.5, 0.2).shape == (0, 2)  # 0.4 box heights gained: under the margin
    # three people in a row, each given a neighbour's box: the largest gain is taken, each position once
    row = np.array([[0, 0, 40, 100], [30, 0, 40, 100], [60, 0, 40, 100]], float)
    assert swapped_pairs(row, row[[2, 1, 0]], 0.3, 0.1).tolist() == [[0, 2]]


def test_the_stage_undoes_a_swap_of_recent_tracks_only_and_follows_the_camera():
    table = table_of([[0, 0, 40, 100], [20, 0, 40, 100], [300, 0, 40, 100]], [TrackState.CONFIRMED] * 3)
    table.detection_box[:] = [[0, 0, 40, 100], [20, 0, 40, 100], [300, 0, 40, 100]]
    table.time_since_update[:] = 1.0  # matched in the previous frame, then predicted
    confident = default_passes(0.2, 0.5, 0.3, True)[0]
    # the camera moved 15 px right; rows 0 and 1 were handed each other's person
    frame = frame_of([[15, 0, 40, 100], [35, 0, 40, 100], [315, 0, 40, 100]], [0.9] * 3)
    swapped = np.array([[0, 1], [1, 0], [2, 2]])
    stage = SwapGuardStage(SwapGuardConfig())
    assert stage.revise_matches(frame, table, confident, swapped).tolist() == [[0, 0], [1, 1], [2, 2]]
    assert stage.counters() == {"swaps_undone": 1, "swaps_kept": 0, "takeovers_undone": 0, "takeovers_kept": 0}
    table.time_since_update[1] = 3.0  # a track back from two missed frames: its last box is too old to judge
    assert stage.revise_matches(frame, table, confident, swapped).tolist() == swapped.tolist()


def test_a_track_back_from_misses_gives_the_detection_back_to_the_one_that_held_it():
    # Row 0 followed the person in the previous frame; row 1 (lost for two frames, on someone now behind
    # them) took the detection. Row 2 is far away, on its own person.
    table = table_of([[0, 0, 40, 100], [10, 0, 40, 100], [300, 0, 40, 100]], [TrackState.CONFIRMED,
                                                                                 TrackState.LOST,
                                                                                 TrackState.CONFIRMED])
    table.detection_box[:] = [[0, 0, 40, 100], [10, 0, 40, 100], [300, 0, 40, 100]]
    table.time_since_update[:] = [1.0, 3.0, 1.0]
    confident = default_passes(0.2, 0.5, 0.3, True)[0]
    frame = frame_of([[5, 0, 40, 100], [300, 0, 40, 100]], [0.9] * 2)
    stage = SwapGuardStage(SwapGuardConfig())
    taken = np.array([[1, 0], [2, 1]])
    assert stage.revise_matches(frame, table, confident, taken).tolist() == [[0, 0], [2, 1]]
    assert stage.counters()["takeovers_undone"] == 1
    assert SwapGuardStage(SwapGuardConfig(takeovers=False)).revise_matches(
        frame, table, confident, taken).tolist() == taken.tolist()
    # the person moved on by more than the margin (0.4 box heights): the lost track may have them
    far = frame_of([[40, 0, 40, 100], [300, 0, 40, 100]], [0.9] * 2)
    assert stage.revise_matches(far, table, confident, taken).tolist() == taken.tolist()
    # a taker matched in the previous frame keeps a detection that is not clearly nearer the other track
    table.time_since_update[1] = 1.0
    assert stage.revise_matches(frame, table, confident, taken).tolist() == taken.tolist()


def test_the_guard_is_off_by_default_sits_after_the_cnn_and_refuses_bad_margins():
    assert not TrackerConfig().use_swap_guard and Tracker().stage("swap_guard") is None
    names = [s.name for s in Tracker(TrackerConfig(use_cnn=True, use_memory=True, use_swap_guard=True),
                                     embedder=CapEmbedder()).stages]
    assert names == ["cnn", "swap_guard", "memory"]
    with pytest.raises(ValueError, match="SwapGuardConfig.margin"):
        SwapGuardConfig(margin=-0.1)
    with pytest.raises(ValueError, match="SwapGuardConfig.appearance_margin"):
        SwapGuardConfig(appearance_margin=float("nan"))
