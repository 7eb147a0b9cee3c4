# SPDX-License-Identifier: Apache-2.0
"""The ONNX input-size rewrite: hand-built protobuf bytes, and the re-ID network of ../shared when it is there."""

import numpy as np
import pytest

from cnn_fct_tracker.core.appearance.embedding import EmbeddingConfig
from cnn_fct_tracker.core.detection.onnx_input import (
    OnnxFormatError,
    encode_varint,
    with_input_size,
    with_symbolic_input_size,
)


def field(number: int, payload: bytes) -> bytes:
    return encode_varint(number << 3 | 2) + encode_varint(len(payload)) + payload


def dim(value: int) -> bytes:
    return field(1, encode_varint(1 << 3) + encode_varint(value))


def model(dims: list[int], extra_input: bytes = b"") -> bytes:
    """Build a ModelProto with ir_version, a graph holding one node-like field and inputs: what the rewrite walks."""
    shape = b"".join(dim(d) for d in dims)
    value_info = field(1, b"images") + field(2, field(1, encode_varint(1 << 3) + encode_varint(1) + field(2, shape)))
    graph = field(1, b"a node") + field(11, value_info) + extra_input + field(12, b"output")
    return encode_varint(1 << 3) + encode_varint(8) + field(7, graph) + field(8, b"opset")


def test_only_the_first_inputs_height_and_width_change():
    second = field(11, field(1, b"other") + field(2, field(1, field(2, b"".join(dim(d) for d in (1, 3, 5, 7))))))
    original = model([1, 3, 256, 128], second)
    assert with_input_size(original, 256, 128) == original  # the same size: the same bytes
    assert with_input_size(original, 192, 96) == model([1, 3, 192, 96], second)
    assert with_input_size(original, 300, 1000) == model([1, 3, 300, 1000], second)  # 2-byte varints: lengths grow


def test_the_symbolic_size_names_height_and_width_and_a_fixed_size_returns():
    original = model([1, 3, 256, 128])
    symbolic = with_symbolic_input_size(original)
    assert field(1, field(2, b"height")) + field(1, field(2, b"width")) in symbolic  # dim_param records
    assert with_input_size(symbolic, 256, 128) == original  # back to fixed: the same bytes


def test_a_session_of_the_symbolic_size_runs_at_any_size(tmp_path):
    pytest.importorskip("onnxruntime")
    from cnn_fct_tracker.core.model_files import open_onnx_session
    from test.test_detectors import onnx_model

    path = onnx_model(tmp_path / "identity.onnx", [1, 3, 64, 64], [1, 3, 64, 64])
    session = open_onnx_session(path, 1, with_symbolic_input_size(path.read_bytes()))
    assert session.get_inputs()[0].shape == [1, 3, "height", "width"]
    for height, width in ((64, 64), (32, 96), (320, 416)):
        blob = np.arange(3 * height * width, dtype=np.float32).reshape(1, 3, height, width)
        np.testing.assert_array_equal(session.run(None, {"x": blob})[0], blob)


@pytest.mark.parametrize("data, message", [(model([1, 3, 8]), "3 dimensions"), (b"\x08", "truncated"),
                                           (encode_varint(1 << 3) + b"\x01", "no graph found"),
                                           (b"\x0b", "wire type 3")])
def test_what_is_not_an_onnx_model_is_refused(data, message):
    with pytest.raises(OnnxFormatError, match=message):
        with_input_size(data, 192, 96)


@pytest.mark.parametrize("kwargs, field_name", [({"input_height": 192}, "both"), ({"input_height": 8, "input_width": 8},
                                                                                  "input_height"),
                                                ({"input_height": 192, "input_width": 9.5}, "input_width")])
def test_config_names_the_field(kwargs, field_name):
    with pytest.raises(ValueError, match=field_name):
        EmbeddingConfig(**kwargs)


def test_the_reid_network_runs_at_another_size(shared_dir, tmp_path):
    from cnn_fct_tracker.core.appearance.embedding import OnnxReidEmbedder
    from cnn_fct_tracker.core.model_files import ModelLoadError

    path = shared_dir / "models" / "osnet_x0_25_msmt17.onnx"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    from cnn_fct_tracker.core.data.mot import MotSequence

    sequence = MotSequence(shared_dir / "data" / "mot15" / "train" / "TUD-Stadtmitte")
    _, image = next(iter(sequence.frames(1, 1)))
    gt = sequence.ground_truth()
    boxes = gt.boxes_tlwh[gt.frames == 1][:2]  # two people of the first frame
    native = OnnxReidEmbedder(EmbeddingConfig(model_path=str(path), threads=1))
    same = OnnxReidEmbedder(EmbeddingConfig(model_path=str(path), threads=1, input_height=256, input_width=128))
    small = OnnxReidEmbedder(EmbeddingConfig(model_path=str(path), threads=1, input_height=192, input_width=96))
    assert (small.height, small.width) == (192, 96)
    np.testing.assert_array_equal(native.embed(image, boxes), same.embed(image, boxes))
    features = small.embed(image, boxes)
    assert features.shape == (2, 512) and np.allclose(np.linalg.norm(features, axis=1), 1.0, atol=1e-5)
    # Each person at the smaller crop size is still closer to itself at the file's size than to the other person.
    reference = native.embed(image, boxes)
    similarity = features @ reference.T
    assert similarity[0, 0] > similarity[0, 1] and similarity[1, 1] > similarity[1, 0]
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"\x08\x01")
    with pytest.raises(ModelLoadError, match="cannot set its input to 192x96"):
        OnnxReidEmbedder(EmbeddingConfig(model_path=str(broken), input_height=192, input_width=96))
