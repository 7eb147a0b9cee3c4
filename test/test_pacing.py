# SPDX-License-Identifier: Apache-2.0
"""ReplayPacer on scripted stamps and wall times: when a frame waits, what an answer clears, the clock's pause."""

import pytest

from cnn_fct_tracker.core.runtime.pacing import ReplayPacer


def test_the_next_frame_waits_at_max_unanswered_and_the_answer_releases_it():
    pacer = ReplayPacer(max_unanswered=2, timeout_s=10.0)
    assert not pacer.must_hold(0.0)
    pacer.sent(100)
    assert not pacer.must_hold(0.1)
    pacer.sent(200)
    assert pacer.must_hold(0.2) and pacer.holding and pacer.holds == 1
    assert pacer.must_hold(0.5) and pacer.holds == 1  # the same hold, still waiting
    assert pacer.paused_s(0.7) == pytest.approx(0.5)  # the clock stands still from 0.2 on
    pacer.answered(100)
    assert pacer.unanswered == 1
    assert not pacer.must_hold(0.9) and not pacer.holding
    assert pacer.held_s == pytest.approx(0.7) and pacer.paused_s(5.0) == pytest.approx(0.7)


def test_an_answer_answers_every_earlier_frame_so_a_skipped_one_never_blocks():
    pacer = ReplayPacer(max_unanswered=3, timeout_s=10.0)
    for stamp in (100, 200, 300, 400):
        pacer.sent(stamp)
    pacer.answered(300)  # 100 and 200 never answered on their own (the graph skipped them)
    assert pacer.unanswered == 1
    pacer.answered(50)  # an answer for a stamp never sent here changes nothing
    assert pacer.unanswered == 1
    pacer.answered(400)
    assert pacer.unanswered == 0


def test_a_hold_longer_than_the_timeout_ends_pacing_for_the_run():
    pacer = ReplayPacer(max_unanswered=1, timeout_s=2.0)
    pacer.sent(1)
    assert pacer.must_hold(10.0)
    assert pacer.must_hold(11.9)
    assert not pacer.must_hold(12.5) and pacer.timed_out
    pacer.sent(2)
    pacer.sent(3)
    assert not pacer.must_hold(13.0)  # never again
    assert pacer.holds == 1 and pacer.held_s == pytest.approx(2.5)


def test_restart_forgets_the_frames_in_flight():
    pacer = ReplayPacer(max_unanswered=1, timeout_s=1.0)
    pacer.sent(500)
    pacer.restart()  # a loop's next pass: its stamps start again below 500
    assert pacer.unanswered == 0 and not pacer.must_hold(0.0)


@pytest.mark.parametrize("max_unanswered, timeout_s, named", [
    (0, 1.0, "ReplayPacer.max_unanswered"), (2.5, 1.0, "ReplayPacer.max_unanswered"),
    (True, 1.0, "ReplayPacer.max_unanswered"), (3, 0.0, "ReplayPacer.timeout_s"),
    (3, float("nan"), "ReplayPacer.timeout_s")])
def test_bad_settings_are_refused_naming_the_field(max_unanswered, timeout_s, named):
    with pytest.raises(ValueError, match=named):
        ReplayPacer(max_unanswered, timeout_s)
