# SPDX-License-Identifier: Apache-2.0
"""Score-scale independence (issue 23 §1): the thresholds mean the same for a detector on any score scale.

A synthetic stream with its scores x140, x100 or as logits tracks like the same stream in [0, 1]; a calibrated
stream is untouched bit for bit; ``auto`` warns once, naming the range found; the explicit ``score_scale``
options override it; the map keeps every frame's order; on MOT15's raw ACF scores the defaults track.
"""

import hashlib
import logging
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.core.config_io import build
from cnn_fct_tracker.core.data.mot import MotSequence, format_results
from cnn_fct_tracker.core.data.synth import SynthConfig, generate
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.score_scale import PRIOR_WEIGHT, REFERENCE_QUANTILES, SKETCH_SIZE, ScoreScale
from cnn_fct_tracker.core.tracking.tracker import IdCounter, Tracker, TrackerConfig

LOGGER_NAME = "cnn_fct_tracker.core.tracking.score_scale"

#: Share of the [0, 1] run's reported rows the rescaled run reports too (same frame, same box, the same track
#: under a one-to-one map of IDs), at least. Measured on the three scenes below (3 false positives a frame
#: scoring 0.05-0.65): x140 and x100 0.94-0.98, logits 0.95-0.97; the x140 scores clipped to 1 instead:
#: 0.72-0.82 (0.72 on the third, the one tested). The rank map does not know the form of the rescaling;
#: ``max`` and ``logit`` do (1.0).
SAME_TRACKS = 0.85
CLIPPED_AT_MOST = 0.80


def logit(scores):
    p = np.clip(scores, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


RESCALINGS = {"x140": lambda s: s * 140.0, "x100": lambda s: s * 100.0, "logit": logit}


@pytest.fixture(scope="module")
def streams(tmp_path_factory):
    """Three synthetic scenes' detections (scores in [0.05, 1], false positives below 0.65), frame by frame."""
    out = []
    for seed in (1, 2, 3):
        root = generate(SynthConfig(name=f"SCALE{seed}", num_frames=150, num_walkers=10, seed=seed,
                                    det_false_positives=3.0),
                        tmp_path_factory.mktemp(f"scale{seed}"))
        sequence = MotSequence(root)
        table = sequence.detections()
        out.append([table.frame(index) for index in range(1, sequence.info.length + 1)])
    return out


def rescaled(frames, scale):
    return [Detections(d.boxes_tlwh, scale(d.scores), d.class_ids) for d in frames]


def track(frames, **config):
    tracker = Tracker(TrackerConfig(**config), IdCounter(), frame_rate=25.0)
    return [(index, tracker.update(detections)) for index, detections in enumerate(frames, start=1)], tracker


def rows_of(run):
    return [(index, int(track_id), tuple(np.round(box, 6)))
            for index, outputs in run for track_id, box in zip(outputs.track_ids, outputs.boxes_tlwh)]


def same_tracks(a, b):
    """Share of rows in both runs at the same frame and box and on the same track (IDs mapped one-to-one)."""
    a, b = rows_of(a), rows_of(b)
    in_b = {(frame, box): track_id for frame, track_id, box in b}
    pairs = Counter((track_id, in_b[(frame, box)]) for frame, track_id, box in a if (frame, box) in in_b)
    mapping, taken = {}, set()
    for (ours, theirs), _ in pairs.most_common():
        if ours not in mapping and theirs not in taken:
            mapping[ours] = theirs
            taken.add(theirs)
    same = sum(in_b.get((frame, box)) == mapping.get(track_id) for frame, track_id, box in a)
    return same / max(len(a), len(b), 1)


def digest(run):
    return hashlib.sha256(format_results(run).encode()).hexdigest()


@pytest.mark.parametrize("name", sorted(RESCALINGS))
def test_a_rescaled_stream_tracks_like_the_calibrated_one(streams, name, caplog):
    for frames in streams:
        calibrated, _ = track(frames)
        with caplog.at_level(logging.WARNING, logger=LOGGER_NAME):
            scaled, tracker = track(rescaled(frames, RESCALINGS[name]))
        assert tracker.score_scale.mapping
        assert same_tracks(calibrated, scaled) >= SAME_TRACKS
        for _, outputs in scaled:  # the tracks carry scores on the calibrated scale
            assert np.all((outputs.scores >= 0) & (outputs.scores <= 1))


def test_without_the_map_the_x140_stream_does_not(streams):
    """What the map is for: clipped to 1, every x140 score clears every threshold and false positives start tracks."""
    frames = streams[2]
    calibrated, _ = track(frames)
    clipped, _ = track(rescaled(frames, RESCALINGS["x140"]), score_scale="calibrated")
    assert same_tracks(calibrated, clipped) < CLIPPED_AT_MOST


def test_auto_does_not_depend_on_the_unit(streams):
    """Ranks and the prior are invariant under a positive rescaling: x100 and x140 give the same tracks."""
    frames = streams[0]
    x100, _ = track(rescaled(frames, RESCALINGS["x100"]))
    x140, _ = track(rescaled(frames, RESCALINGS["x140"]))
    assert same_tracks(x100, x140) == 1.0


@pytest.mark.parametrize("name,config", [("x140", {"score_scale": "max", "score_max": 140.0}),
                                         ("logit", {"score_scale": "logit"})])
def test_the_explicit_scale_recovers_the_calibrated_tracks(streams, name, config):
    frames = streams[1]
    calibrated, _ = track(frames)
    explicit, tracker = track(rescaled(frames, RESCALINGS[name]), **config)
    assert same_tracks(calibrated, explicit) == 1.0 and not tracker.score_scale.mapping


def test_rank_maps_an_uncalibrated_detector_in_0_1_as_auto_maps_it_scaled(streams):
    """``rank`` is for scores in [0, 1] that are not calibrated (``auto`` cannot tell): the same map, from frame 1."""
    frames = streams[1]
    ranked, tracker = track(frames, score_scale="rank")
    assert tracker.score_scale.mapping
    assert same_tracks(ranked, track(rescaled(frames, RESCALINGS["x140"]))[0]) == 1.0


def test_a_calibrated_stream_is_untouched_bit_for_bit(streams):
    frames = streams[2]
    auto, tracker = track(frames)
    assert not tracker.score_scale.mapping
    assert digest(auto) == digest(track(frames, score_scale="calibrated")[0])
    detections = frames[5]
    assert ScoreScale("auto")(detections) is detections
    # The tracks carry the detections' own scores, not mapped ones.
    scores = {round(float(s), 9) for d in frames for s in d.scores}
    assert all(round(float(s), 9) in scores for _, outputs in auto for s in outputs.scores)


def test_the_warning_fires_once_naming_the_range_found(streams, caplog):
    frames = rescaled(streams[0], RESCALINGS["x140"])
    first = next(d for d in frames if len(d))
    with caplog.at_level(logging.WARNING, logger=LOGGER_NAME):
        track(frames)
    records = [r for r in caplog.records if r.name == LOGGER_NAME]
    assert len(records) == 1
    message = records[0].getMessage()
    low, high = first.scores.min(), first.scores.max()
    assert f"{low:.4g} to {high:.4g} in 1 frame" in message and "outside [0, 1]" in message
    assert "score_scale" in message


def test_the_explicit_options_override_auto(caplog):
    boxes = [[10, 10, 20, 40], [50, 10, 20, 40], [90, 10, 20, 40]]
    raw = Detections.from_tlwh(boxes, [14.0, 70.0, 140.0])
    assert ScoreScale("max", 140.0)(raw).scores.tolist() == [0.1, 0.5, 1.0]
    assert np.allclose(ScoreScale("logit")(Detections.from_tlwh(boxes, [-2.0, 0.0, 2.0])).scores,
                       1 / (1 + np.exp([2.0, 0.0, -2.0])))
    with caplog.at_level(logging.WARNING, logger=LOGGER_NAME):
        calibrated = ScoreScale("calibrated")
        assert calibrated(raw).scores.tolist() == [1.0, 1.0, 1.0] and not calibrated.mapping
        calibrated(raw)
        over = ScoreScale("max", 100.0)
        assert over(raw).scores.tolist() == [0.14, 0.7, 1.0]
    messages = [r.getMessage() for r in caplog.records if r.name == LOGGER_NAME]
    assert len(messages) == 2  # never a silent clip, once per tracker
    assert "clipped" in messages[0] and "14 to 140" in messages[0]
    assert "score_max = 100" in messages[1]
    # The tracker takes the option from its configuration; a params file spells it as two keys.
    config = build(TrackerConfig, {"score_scale": "max", "score_max": "140"})
    assert Tracker(config).score_scale.scale == "max" and Tracker(config).score_scale.score_max == 140.0


def test_the_configuration_refuses_unknown_scales():
    with pytest.raises(ValueError, match="score_scale must be one of auto, rank, calibrated, logit, max"):
        TrackerConfig(score_scale="percent")
    with pytest.raises(ValueError, match="score_max must be > 0"):
        TrackerConfig(score_max=0.0)


def test_reconfigure_keeps_what_was_learned_unless_the_scale_changes():
    tracker = Tracker()
    tracker.update(Detections.from_tlwh([[10, 10, 20, 40]], [80.0]))
    learned = tracker.score_scale
    tracker.reconfigure(TrackerConfig(high_score_threshold=0.5))
    tracker.frame_rate = 10.0
    tracker.reset()
    assert tracker.score_scale is learned and learned.mapping
    tracker.reconfigure(TrackerConfig(score_scale="max", score_max=100.0))
    assert tracker.score_scale is not learned and tracker.score_scale.scale == "max"


def test_the_first_frame_is_judged_against_zero_not_spread_over_the_reference():
    """Six people scoring 52-118 on ACF's scale: not half of them below the high threshold for lack of history."""
    scores = np.array([52.4, 60.0, 75.0, 90.0, 100.0, 117.9])
    mapped = ScoreScale("auto")(Detections.from_tlwh(np.tile([10.0, 10, 20, 40], (6, 1)), scores)).scores
    assert np.all(mapped >= 0.6)
    prior_only = np.interp((scores - 0) / 117.9, np.linspace(0, 1, len(REFERENCE_QUANTILES)), REFERENCE_QUANTILES)
    ranks = (np.arange(6) + 0.5) / 6
    expected = np.interp((6 * ranks + PRIOR_WEIGHT * (scores / 117.9)) / (6 + PRIOR_WEIGHT),
                         np.linspace(0, 1, len(REFERENCE_QUANTILES)), REFERENCE_QUANTILES)
    assert np.allclose(mapped, expected) and not np.allclose(mapped, prior_only)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.floats(-50.0, 500.0, allow_nan=False), min_size=0, max_size=40), min_size=1,
                max_size=12))
def test_the_map_keeps_every_frames_order_and_ties(frames):
    scale = ScoreScale("auto")
    for scores in frames:
        scores = np.asarray(scores, dtype=np.float64)
        mapped = scale(Detections.from_tlwh(np.tile([10.0, 10, 20, 40], (len(scores), 1)), scores)).scores
        if scale.mapping:
            assert np.all((mapped >= REFERENCE_QUANTILES[0]) & (mapped <= REFERENCE_QUANTILES[-1]))
        for i in range(len(scores)):
            for j in range(len(scores)):
                if scores[i] < scores[j]:
                    assert mapped[i] < mapped[j]
                elif scores[i] == scores[j]:
                    assert mapped[i] == mapped[j]


def test_the_running_distribution_is_bounded_and_keeps_its_weight():
    scale = ScoreScale("auto")
    rng = np.random.default_rng(0)
    boxes = np.tile([10.0, 10, 20, 40], (500, 1))
    for _ in range(30):
        scores = rng.normal(50, 20, 500)
        mapped = scale(Detections.from_tlwh(boxes, scores)).scores
        assert len(scale._values) <= SKETCH_SIZE
        order = np.argsort(scores)
        assert np.all(np.diff(mapped[order]) > 0)
    assert scale._weights.sum() == pytest.approx(30 * 500)
    # After 15,000 scores the map is the distribution's: the median maps near the reference's median.
    median = scale(Detections.from_tlwh(boxes[:1], [50.0])).scores[0]
    assert abs(median - np.interp(0.5, np.linspace(0, 1, len(REFERENCE_QUANTILES)), REFERENCE_QUANTILES)) < 0.02


def test_auto_starts_from_the_latest_frames_it_kept_aside():
    scale = ScoreScale("auto")
    boxes = np.tile([10.0, 10, 20, 40], (10, 1))
    rng = np.random.default_rng(1)
    for _ in range(1000):  # 10,000 scores in [0, 1]: passed through, the latest ~SKETCH_SIZE kept, unsorted
        detections = Detections.from_tlwh(boxes, rng.random(10))
        assert scale(detections) is detections
    assert not scale.mapping and SKETCH_SIZE <= scale._pending_count < SKETCH_SIZE + 10 and not len(scale._values)
    mapped = scale(Detections.from_tlwh(boxes[:2], [0.5, 1.5])).scores
    assert scale.mapping and not scale._pending and len(scale._values) == scale._weights.sum() <= SKETCH_SIZE + 12
    assert 0.6 < mapped[0] < mapped[1] <= REFERENCE_QUANTILES[-1]  # 0.5 is mid-way in what came before


def test_mot15_acf_raw_scores_track_with_the_defaults(tmp_path, shared_dir):
    """MOT15's public ACF detections, scores -0.5..139 given raw: the defaults track (before: HOTA 35.6, 300 IDSW)."""
    from cnn_fct_tracker.core.data.evaluation import evaluate
    from cnn_fct_tracker.core.data.mot import write_results
    from cnn_fct_tracker.core.runtime.pipeline import track_sequence

    roots = [shared_dir / "data" / "mot15" / "train" / name for name in ("TUD-Stadtmitte", "PETS09-S2L1")]
    if not all((root / "det" / "det.txt").is_file() for root in roots):
        pytest.skip("MOT15 TUD-Stadtmitte / PETS09-S2L1 detections not found")
    results = []
    for root in roots:
        assert MotSequence(root).detections().scores.max() > 100  # raw, as published
        results.append(tmp_path / f"{root.name}.txt")
        write_results(results[-1], track_sequence(MotSequence(root), TrackerConfig()).rows)
    combined = evaluate(roots, results).metrics["COMBINED"]
    # Measured 45.3 / 63.6 / 71 (docs/benchmark_report.md, "Score scales"); bounds leave room between machines.
    assert combined["HOTA"] >= 0.44 and combined["IDF1"] >= 0.62 and combined["IDSW"] <= 90
