# SPDX-License-Identifier: Apache-2.0
"""onnx_writer: the protobuf it writes is an ONNX network onnxruntime runs, with the values written."""

import numpy as np
import pytest

from cnn_fct_tracker.core.detection import onnx_writer
from cnn_fct_tracker.core.detection.onnx_input import with_input_size

onnxruntime = pytest.importorskip("onnxruntime")


def session(content: bytes):
    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3
    return onnxruntime.InferenceSession(content, options, providers=["CPUExecutionProvider"])


def conv_relu_model(weight: np.ndarray, bias: np.ndarray, **attributes) -> bytes:
    nodes = [onnx_writer.node("Conv", ["x", "w", "b"], ["c"], **attributes), onnx_writer.node("Relu", ["c"], ["y"])]
    weights = [onnx_writer.float_tensor("w", weight), onnx_writer.float_tensor("b", bias)]
    return onnx_writer.model("test", nodes, weights,
                             [onnx_writer.float_value("x", [1, weight.shape[1], "height", "width"])],
                             [onnx_writer.float_value("y", [1, weight.shape[0], None, None])])


def test_a_strided_convolution_and_relu_give_the_hand_computed_values():
    """A 2x2 stride-2 kernel of ones minus 4 x bias 1: each output is relu(sum of its 2x2 block + 1), by hand."""
    weight = np.ones((1, 1, 2, 2), np.float32)
    content = conv_relu_model(weight, np.array([1.0], np.float32), kernel_shape=[2, 2], strides=[2, 2])
    x = np.array([[1, 2, 3, 4], [5, 6, 7, 8], [-9, -9, 0, 0], [-9, -9, 0, 1]], np.float32)[None, None]
    (y,) = session(content).run(None, {"x": x})
    np.testing.assert_array_equal(y[0, 0], [[1 + 2 + 5 + 6 + 1, 3 + 4 + 7 + 8 + 1], [0, 2]])


def test_symbolic_sizes_run_any_input_and_the_input_can_be_fixed():
    rng = np.random.default_rng(0)
    weight, bias = rng.normal(size=(3, 2, 3, 1)).astype(np.float32), rng.normal(size=3).astype(np.float32)
    content = conv_relu_model(weight, bias, kernel_shape=[3, 1])
    run = session(content)
    for height, width in ((3, 1), (7, 5), (20, 33)):
        x = rng.normal(size=(1, 2, height, width)).astype(np.float32)
        (y,) = run.run(None, {"x": x})
        expected = np.zeros((3, height - 2, width))
        for out in range(3):
            for row in range(height - 2):
                expected[out, row] = (weight[out, :, :, 0, None] * x[0, :, row:row + 3]).sum(axis=(0, 1)) + bias[out]
        np.testing.assert_allclose(y[0], np.maximum(expected, 0), rtol=1e-5, atol=1e-5)
    fixed = session(with_input_size(content, 7, 5))  # the input rewrite reads what the writer wrote
    assert fixed.get_inputs()[0].shape == [1, 2, 7, 5]


def test_negative_integers_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="only non-negative"):
        onnx_writer.node("Pad", ["x"], ["y"], pads=[0, -1])
