# SPDX-License-Identifier: Apache-2.0
"""Round trips for every encoding, padding and byte order (cv_bridge's test style), and detections."""

import struct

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
    for detection in msg.detections:  # the box is in bbox; the 3-D pose (vision_msgs: in space) stays empty
        pose = detection.results[0].pose
        assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (0.0, 0.0, 0.0)
        assert not np.any(pose.covariance) and (detection.bbox.center.position.x, detection.bbox.size_y) == (2.5, 4.0)


def test_detections_3d_are_the_reported_tracks_with_a_ground_position_in_its_frame():
    from builtin_interfaces.msg import Time

    from cnn_fct_tracker.core.detections import TrackKinematics
    from cnn_fct_tracker.core.tracking.ground_plane import GroundEstimates

    count = 4
    kinematics = TrackKinematics(
        track_ids=np.array([3, 5, 8, 9]), status=np.array([1, 1, 2, 3]), class_ids=np.array([0, 1, 0, 0]),
        scores=np.array([0.9, 0.8, 0.7, 0.6]), boxes_tlwh=np.ones((count, 4)),
        reported=np.array([True, True, True, False]), age_seconds=np.ones(count), seconds_since_update=np.zeros(count),
        hits=np.ones(count, int), mean_xyah=np.zeros((count, 8)), covariance=np.tile(np.eye(8), (count, 1, 1)))
    covariance_xyz = np.tile(np.diag([0.04, 0.09, 0.0]), (count, 1, 1))
    covariance_xyz[:, 0, 1] = covariance_xyz[:, 1, 0] = 0.01
    ground = GroundEstimates(
        positions_xy=np.array([[5.0, 1.0], [np.nan, np.nan], [7.0, -2.0], [9.0, 0.0]]),
        position_covariance=covariance_xyz[:, :2, :2], velocities_xy=np.zeros((count, 2)),
        velocity_covariance=np.zeros((count, 2, 2)), valid=np.array([True, False, True, True]), frame_id="odom",
        positions_z=np.array([0.02, np.nan, 0.0, 0.0]), covariance_xyz=covariance_xyz)
    header = Header(stamp=Time(sec=12, nanosec=5), frame_id="camera_optical_frame")
    msg = conv.detections_3d_msg(kinematics, header, ground, {0: "person", 1: "car"})
    assert msg.header.frame_id == "odom" and msg.header.stamp == header.stamp
    # Track 5 has no ground position and track 9 is not reported (lost): neither is there.
    assert [d.id for d in msg.detections] == ["3", "8"]
    first = msg.detections[0]
    assert first.header == msg.header and first.results[0].hypothesis.class_id == "person"
    assert first.results[0].hypothesis.score == pytest.approx(0.9)
    position = first.results[0].pose.pose.position
    assert (position.x, position.y, position.z) == (5.0, 1.0, 0.02)
    covariance = np.array(first.results[0].pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(covariance[:3, :3], covariance_xyz[0])
    np.testing.assert_array_equal(covariance[3:, 3:], np.eye(3) * conv.UNKNOWN_ROTATION_VARIANCE)
    assert not covariance[:3, 3:].any() and first.results[0].pose.pose.orientation.w == 1.0
    assert (first.bbox.center.position.x, first.bbox.size.x, first.bbox.size.z) == (5.0, 0.0, 0.0)
    # The base frame's estimates (no positions_z): z = 0, covariance of x and y only.
    flat = GroundEstimates(ground.positions_xy, ground.position_covariance, ground.velocities_xy,
                           ground.velocity_covariance, ground.valid, "base_link")
    base = conv.detections_3d_msg(kinematics, header, flat)
    assert base.header.frame_id == "base_link" and base.detections[1].results[0].pose.pose.position.z == 0.0
    assert np.array(base.detections[0].results[0].pose.covariance).reshape(6, 6)[:3, :3].tolist() == \
        covariance_xyz[0].tolist()


def test_stamp_conversion_round_trip():
    for ns in (0, 1, 1_000_000_000, 1_234_567_890_123):
        assert conv.stamp_to_ns(conv.ns_to_stamp(ns)) == ns


# --- CompressedImage (image_transport's "compressed"): every format it writes, the way cv_bridge's tests do ---

def smooth_frame(height=48, width=64, channels=3):
    """Return a gradient with a block: what jpeg keeps well (random noise would measure only the quantiser)."""
    y, x = np.mgrid[0:height, 0:width]
    planes = [(x * 255 // max(width - 1, 1)), (y * 255 // max(height - 1, 1)), ((x + y) * 255 // (width + height))]
    frame = np.dstack(planes[:channels]).astype(np.uint8)
    frame[10:30, 20:40] = 200
    return frame if channels > 1 else frame[:, :, 0]


@pytest.mark.parametrize("pixels, codec, expected_format", [
    (smooth_frame(), "png", "bgr8; png compressed bgr8"),
    (smooth_frame(channels=1), "png", "mono8; png compressed mono8"),
    (smooth_frame(channels=1).astype(np.uint16) * 257, "png", "mono16; png compressed mono16"),
    (smooth_frame().astype(np.uint16) * 257, "png", "bgr16; png compressed bgr16"),
])
def test_png_round_trip_is_exact_in_every_encoding(pixels, codec, expected_format):
    msg = conv.bgr_to_compressed(pixels, codec, header=Header(frame_id="cam"))
    assert msg.format == expected_format and msg.header.frame_id == "cam"
    bgr = conv.compressed_image_to_bgr(msg)
    assert bgr.shape == (48, 64, 3) and bgr.dtype == np.uint8
    eight_bits = (pixels >> 8).astype(np.uint8) if pixels.dtype == np.uint16 else pixels
    expected = np.dstack([eight_bits] * 3) if eight_bits.ndim == 2 else eight_bits
    np.testing.assert_array_equal(bgr, expected)


@pytest.mark.parametrize("channels, expected_format", [(3, "bgr8; jpeg compressed bgr8"),
                                                       (1, "mono8; jpeg compressed mono8")])
def test_jpeg_round_trip_within_tolerance_and_quality_matters(channels, expected_format):
    pixels = smooth_frame(channels=channels)
    expected = pixels if channels == 3 else np.dstack([pixels] * 3)
    errors = {}
    for quality in (95, 10):
        msg = conv.bgr_to_compressed(pixels, "jpeg", quality)
        assert msg.format == expected_format
        errors[quality] = np.abs(conv.compressed_image_to_bgr(msg).astype(int) - expected).mean()
    assert errors[95] < 2.0 < errors[10]  # near-exact at q95, visibly lossy at q10: the option is used


def test_formats_as_image_transport_and_cv_bridge_write_them():
    assert conv.parse_compressed_format("rgb8; jpeg compressed bgr8") == ("jpeg", "bgr8")
    assert conv.parse_compressed_format("mono16; png compressed mono16") == ("png", "mono16")
    for bare, codec in (("jpeg", "jpeg"), ("jpg", "jpeg"), ("png", "png"), ("PNG", "png")):
        assert conv.parse_compressed_format(bare) == (codec, "")
    pixels = smooth_frame()
    png = conv.bgr_to_compressed(pixels, "png")
    for text in ("png", "rgb8; png compressed bgr8", "bgra8; png compressed bgr8"):
        png.format = text  # the camera's own encoding does not change the payload, which is bgr8
        np.testing.assert_array_equal(conv.compressed_image_to_bgr(png), pixels)
    # A payload declared rgb8 holds red first: it comes back swapped into BGR.
    png.format = "rgb8; png compressed rgb8"
    np.testing.assert_array_equal(conv.compressed_image_to_bgr(png), pixels[:, :, ::-1])


def test_size_is_read_from_the_header_without_decoding():
    for codec in ("jpeg", "png"):
        msg = conv.bgr_to_compressed(smooth_frame(7, 5), codec)
        assert conv.encoded_size(np.frombuffer(msg.data, np.uint8)) == (codec, 5, 7)


def corrupt(kind):
    msg = conv.bgr_to_compressed(smooth_frame(), "png" if kind.startswith("png") else "jpeg")
    data = bytes(msg.data)
    if kind == "random bytes":
        msg.data = np.random.default_rng(0).integers(0, 256, 500, dtype=np.uint8).tobytes()
    elif kind == "empty":
        msg.data = b""
    elif kind == "png cut short":
        msg.data = data[: len(data) // 2]
    elif kind == "png pixels scrambled":
        msg.data = data[:40] + bytes(len(data) - 40)
    elif kind == "jpeg header cut":
        msg.data = data[:12]
    return msg


@pytest.mark.parametrize("kind, message", [
    ("random bytes", "data .* neither a jpeg nor a png"), ("empty", "data is empty"),
    ("png cut short", "data .* does not decode"), ("png pixels scrambled", "data .* does not decode"),
    ("jpeg header cut", "data .* jpeg without a frame header"),
])
def test_corrupt_data_raises_conversion_error_naming_data(kind, message):
    with pytest.raises(conv.ConversionError, match=message):
        conv.compressed_image_to_bgr(corrupt(kind))


@pytest.mark.parametrize("text", ["16UC1; compressedDepth png", "bgr8; webp compressed bgr8", "tiff", "",
                                  "bgr8; jpeg compressed yuv422", "bgr8 jpeg compressed bgr8"])
def test_unsupported_formats_raise_conversion_error_naming_format(text):
    msg = conv.bgr_to_compressed(smooth_frame(), "jpeg")
    msg.format = text
    with pytest.raises(conv.ConversionError, match="format"):
        conv.compressed_image_to_bgr(msg)


def test_compressed_pixel_limit_is_checked_before_decoding():
    msg = conv.bgr_to_compressed(np.zeros((100, 100, 3), np.uint8), "png")  # 100x100 of zeros: ~300 bytes
    with pytest.raises(conv.ConversionError, match="100x100 exceeds the limit of 9999"):
        conv.compressed_image_to_bgr(msg, max_pixels=9999)
    assert conv.compressed_image_to_bgr(msg, max_pixels=10_000).shape == (100, 100, 3)


@pytest.mark.parametrize("pixels, codec, quality, message", [
    (smooth_frame(), "webp", 95, "format 'webp'"), (smooth_frame(), "jpeg", 0, "quality 0"),
    (smooth_frame().astype(np.uint16), "jpeg", 95, "uint16"), (np.zeros((4, 4, 2), np.uint8), "png", 95, "shape"),
    (np.zeros((4, 4), np.float32), "png", 95, "float32"),
])
def test_bgr_to_compressed_refuses_what_does_not_fit(pixels, codec, quality, message):
    with pytest.raises(conv.ConversionError, match=message):
        conv.bgr_to_compressed(pixels, codec, quality)


@settings(max_examples=30, deadline=None)
@given(height=st.integers(1, 40), width=st.integers(1, 40), mono=st.booleans(), seed=st.integers(0, 2 ** 16))
def test_png_round_trip_property(height, width, mono, seed):
    pixels = random_pixels("mono8" if mono else "bgr8", height, width, seed)
    bgr = conv.compressed_image_to_bgr(conv.bgr_to_compressed(pixels, "png"))
    np.testing.assert_array_equal(bgr, np.dstack([pixels] * 3) if mono else pixels)


@pytest.mark.parametrize("message_type", ["Detection2DArray", "Image", "CompressedImage"])
@pytest.mark.parametrize("sec, nanosec", [(0, 0), (2, 100_000_000), (1_798_114_007, 999_999_999), (-1, 5)])
def test_the_header_stamp_of_serialized_bytes_equals_the_message_stamp(message_type, sec, nanosec):
    import sensor_msgs.msg
    import vision_msgs.msg
    from rclpy.serialization import serialize_message

    msg = getattr(vision_msgs.msg if message_type == "Detection2DArray" else sensor_msgs.msg, message_type)()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, "camera"
    data = serialize_message(msg)
    assert conv.serialized_header_stamp_ns(data) == sec * 1_000_000_000 + nanosec
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", sec, nanosec) + data[12:]
    assert conv.serialized_header_stamp_ns(big_endian) == sec * 1_000_000_000 + nanosec


def test_bytes_too_short_for_a_header_stamp_are_a_conversion_error():
    with pytest.raises(conv.ConversionError, match="11 bytes is too short"):
        conv.serialized_header_stamp_ns(b"\x00\x01\x00\x00" + b"\x00" * 7)
