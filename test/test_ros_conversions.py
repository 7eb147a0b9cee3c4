# SPDX-License-Identifier: Apache-2.0
"""Round trips for every encoding, padding and byte order (cv_bridge's test style), and detections."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detections import Detections, TrackOutputs  # noqa: E402

ENCODINGS = sorted(conv.ENCODINGS)


def random_pixels(encoding, height, width, seed=0):
    dtype, channels = conv.ENCODINGS[encoding]
    shape = (height, width) if channels == 1 else (height, width, channels)
    return np.random.default_rng(seed).integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)


def padded_message(pixels, encoding, padding, big_endian):
    """Build by hand an Image with ``padding`` junk bytes after every row."""
    dtype, channels = conv.ENCODINGS[encoding]
    height, width = pixels.shape[:2]
    rows = pixels.astype(dtype.newbyteorder(">" if big_endian else "<")).reshape(height, -1).view(np.uint8)
    junk = np.full((height, padding), 0xAB, np.uint8)
    msg = Image(height=height, width=width, encoding=encoding, is_bigendian=big_endian,
                step=width * channels * dtype.itemsize + padding)
    msg.data = np.concatenate([rows, junk], axis=1).tobytes()
    return msg


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("big_endian", [False, True])
def test_round_trip_every_encoding_and_byte_order(encoding, big_endian):
    pixels = random_pixels(encoding, 7, 5)
    msg = conv.numpy_to_image(pixels, encoding, big_endian=big_endian)
    assert msg.step == 5 * pixels.itemsize * (1 if pixels.ndim == 2 else pixels.shape[2])
    np.testing.assert_array_equal(conv.image_to_numpy(msg), pixels)


@settings(max_examples=60, deadline=None)
@given(encoding=st.sampled_from(ENCODINGS), height=st.integers(1, 9), width=st.integers(1, 9),
       padding=st.integers(0, 7), big_endian=st.booleans(), seed=st.integers(0, 2 ** 16))
def test_padded_rows_and_byte_order_property(encoding, height, width, padding, big_endian, seed):
    pixels = random_pixels(encoding, height, width, seed)
    np.testing.assert_array_equal(conv.image_to_numpy(padded_message(pixels, encoding, padding, big_endian)), pixels)


def test_bgr_view_of_other_encodings():
    bgr = random_pixels("bgr8", 4, 3)
    rgb = bgr[:, :, ::-1].copy()
    np.testing.assert_array_equal(conv.image_to_bgr(conv.numpy_to_image(rgb, "rgb8")), bgr)
    bgra = np.dstack([bgr, np.full((4, 3), 255, np.uint8)])
    np.testing.assert_array_equal(conv.image_to_bgr(conv.numpy_to_image(bgra, "bgra8")), bgr)
    mono16 = np.full((2, 2), 0x1234, np.uint16)
    assert conv.image_to_bgr(conv.numpy_to_image(mono16, "mono16")).tolist()[0][0] == [0x12] * 3


@pytest.mark.parametrize("mutate, message", [
    (lambda m: setattr(m, "encoding", "yuv422"), "unsupported encoding"),
    (lambda m: setattr(m, "step", 2), "step"),
    (lambda m: setattr(m, "height", 9), "data has"),
    (lambda m: setattr(m, "width", 0), "zero size"),
])
def test_inconsistent_messages_raise_conversion_error(mutate, message):
    msg = conv.numpy_to_image(random_pixels("bgr8", 4, 3), "bgr8")
    mutate(msg)
    with pytest.raises(conv.ConversionError, match=message):
        conv.image_to_numpy(msg)


def test_pixel_limit():
    msg = conv.numpy_to_image(random_pixels("mono8", 10, 10), "mono8")
    with pytest.raises(conv.ConversionError, match="exceeds"):
        conv.image_to_numpy(msg, max_pixels=99)


def test_detections_round_trip_and_layout():
    header = Header(frame_id="cam")
    detections = Detections(np.array([[10.0, 20.0, 30.0, 60.0], [0.5, 1.5, 2.0, 4.0]]), np.array([0.9, 0.2]),
                            np.array([0, 0]))
    msg = conv.detections_to_msg(detections, header)
    first = msg.detections[0]
    assert (first.bbox.center.position.x, first.bbox.center.position.y) == (25.0, 50.0)
    assert (first.bbox.size_x, first.bbox.size_y) == (30.0, 60.0)
    assert first.results[0].hypothesis.class_id == "person" and first.id == ""
    assert first.header.frame_id == "cam"
    back = conv.msg_to_detections(msg)
    np.testing.assert_array_equal(back.boxes_tlwh, detections.boxes_tlwh)
    np.testing.assert_array_equal(back.scores, detections.scores)


def test_tracks_carry_their_ids_as_strings():
    tracks = TrackOutputs(np.array([7, 42]), np.array([[1.0, 2.0, 3.0, 4.0]] * 2), np.array([0.5, 0.6]),
                          np.array([0, 0]))
    msg = conv.tracks_to_msg(tracks, Header())
    assert [d.id for d in msg.detections] == ["7", "42"]
    assert conv.msg_to_tracks(msg).track_ids.tolist() == [7, 42]


def test_stamp_conversion_round_trip():
    for ns in (0, 1, 1_000_000_000, 1_234_567_890_123):
        assert conv.stamp_to_ns(conv.ns_to_stamp(ns)) == ns
