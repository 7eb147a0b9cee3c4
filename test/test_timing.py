# SPDX-License-Identifier: Apache-2.0
import pytest

from cnn_fct_tracker.core.runtime.timing import FrameClock, StampEvent, StampPairer

MS40 = 40_000_000


def test_frame_clock_events_and_dt():
    clock = FrameClock(frame_rate=25.0)
    assert clock.step(1_000_000_000) == (1.0, StampEvent.FIRST)
    assert clock.step(1_000_000_000 + MS40) == (1.0, StampEvent.NEXT)
    assert clock.step(1_000_000_000 + 4 * MS40) == (3.0, StampEvent.GAP)
    assert clock.step(1_000_000_000 + 4 * MS40) == (1.0, StampEvent.DUPLICATE)
    assert clock.step(1_000_000_000 + 2 * MS40) == (1.0, StampEvent.STALE)  # out of order: the clock stays
    assert clock.step(1_000_000_000 + 5 * MS40) == (1.0, StampEvent.NEXT)
    assert clock.step(0)[1] == StampEvent.BACKWARD  # more than reset_jump (1 s) back: a looping bag
    assert clock.step(MS40 + 1) == (1.0, StampEvent.NEXT)  # 1 ns of jitter changes nothing


def test_frame_clock_infers_the_period_and_is_not_fooled_by_a_drop():
    clock = FrameClock()
    clock.step(0)
    assert clock.step(MS40) == (1.0, StampEvent.NEXT)
    assert clock.step(2 * MS40) == (1.0, StampEvent.NEXT)
    assert clock.step(5 * MS40) == (3.0, StampEvent.GAP)
    assert clock.step(6 * MS40) == (1.0, StampEvent.NEXT)


def test_pairer_matches_exact_stamps_in_either_order():
    pairer = StampPairer()
    assert pairer.add_image(1, "i1") == []
    [ready] = pairer.add_detections(1, "d1")
    assert (ready.stamp_ns, ready.detections, ready.image) == (1, "d1", "i1")
    assert pairer.add_detections(2, "d2") == []
    [ready] = pairer.add_image(2, "i2")
    assert (ready.detections, ready.image) == ("d2", "i2")


def test_pairer_releases_detections_whose_image_was_lost():
    pairer = StampPairer()
    assert pairer.add_detections(1, "d1") == []
    ready = pairer.add_image(2, "i2")  # image 1 never came
    assert [(r.stamp_ns, r.image) for r in ready] == [(1, None)]
    [late] = pairer.add_detections(1, "d1-late")  # older than the newest image: cannot be paired any more
    assert late.image is None


def test_pairer_is_bounded():
    pairer = StampPairer(max_images=3, max_pending=2)
    for stamp in range(10):
        pairer.add_image(stamp, stamp)
    assert pairer.evicted_images == 7
    pairer = StampPairer(max_images=3, max_pending=2)
    released = []
    for stamp in range(100, 105):
        released += pairer.add_detections(stamp, stamp)
    assert [r.stamp_ns for r in released] == [100, 101, 102]


def _interleavings(first: list, second: list):
    """Every merge of two sequences that keeps each one's order."""
    if not first or not second:
        yield first + second
        return
    for rest in _interleavings(first[1:], second):
        yield [first[0]] + rest
    for rest in _interleavings(first, second[1:]):
        yield [second[0]] + rest


def test_pairer_answers_every_detections_message_of_a_stamp_sent_twice_in_any_order():
    orders = list(_interleavings([("image", "i1"), ("image", "i1-again")], [("dets", "d1"), ("dets", "d1-again")]))
    assert len(orders) == 6
    for order in orders:
        pairer = StampPairer()
        pairer.add_image(0, "i0")
        released = pairer.add_detections(0, "d0")
        for kind, value in order:
            released += pairer.add_image(1, value) if kind == "image" else pairer.add_detections(1, value)
        assert [r.detections for r in released] == ["d0", "d1", "d1-again"], order
        assert all(r.image is not None for r in released), order  # no detections lost their image


def test_image_watchdog_times_out_only_while_detections_wait_in_vain():
    from cnn_fct_tracker.core.runtime.timing import ImageWatchdog

    watchdog = ImageWatchdog(0.5)
    assert not watchdog.check(100.0)  # nothing waits: no clock running, however long the start takes
    watchdog.detections_arrived(100.0)
    watchdog.detections_arrived(100.3)  # the oldest waiting one counts
    assert not watchdog.check(100.5) and watchdog.waiting
    assert watchdog.check(100.6) and not watchdog.waiting
    assert not watchdog.check(200.0)  # reported once
    assert watchdog.image_arrived() and watchdog.waiting  # images are back
    watchdog.detections_arrived(201.0)
    assert not watchdog.image_arrived()  # its image came: the clock stops
    assert not watchdog.check(300.0)
    assert not ImageWatchdog(0.0).check(1e9)  # 0 waits for ever
    with pytest.raises(ValueError, match="timeout"):
        ImageWatchdog(-1.0)


def test_pairer_releases_what_waits_without_images():


    pairer = StampPairer(5, 5)
    assert pairer.add_detections(10, "a") == [] and pairer.add_detections(20, "b") == []
    assert pairer.pending_count == 2
    released = pairer.release_pending()
    assert [(p.stamp_ns, p.detections, p.image) for p in released] == [(10, "a", None), (20, "b", None)]
    assert pairer.pending_count == 0


def test_image_pairing_stops_waiting_for_images_that_do_not_come_and_resumes():
    from cnn_fct_tracker.core.runtime.timing import ImagePairing

    pairing = ImagePairing(use_image=True, cache_size=10, timeout=0.5)
    assert pairing.add_detections(1, "d1", now=0.0) == []  # waits for its image
    assert pairing.check(0.4) is None
    released = pairing.check(0.6)
    assert [(p.stamp_ns, p.detections, p.image) for p in released] == [(1, "d1", None)]
    assert [p.image for p in pairing.add_detections(2, "d2", now=0.7)] == [None]  # straight through now
    ready, resumed = pairing.add_image(3, "i3")
    assert ready == [] and resumed
    assert [(p.detections, p.image) for p in pairing.add_detections(3, "d3", now=0.8)] == [("d3", "i3")]
    alone = ImagePairing(use_image=False, cache_size=10, timeout=0.5)
    assert [(p.detections, p.image) for p in alone.add_detections(5, "d5", now=0.0)] == [("d5", None)]
