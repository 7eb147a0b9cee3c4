# SPDX-License-Identifier: Apache-2.0
"""Give an ONNX network's first input another fixed height and width, without the ``onnx`` package.

onnxruntime refuses an input of any other size than the one the file declares, and overrides only
symbolic dimensions. A fully convolutional re-ID network (OSNet: convolutions, then global pooling)
runs at any size, and at 192x96 it costs half of 256x128 (docs/benchmark_report.md). This rewrites
the four nested length-delimited protobuf records that hold the declared shape
(``ModelProto.graph -> GraphProto.input[0] -> ValueInfoProto.type -> TypeProto.tensor_type ->
TypeProto.Tensor.shape``, dimensions 2 and 3); every other byte of the file is copied unchanged.
"""

from __future__ import annotations

from .protobuf_wire import (  # noqa: F401 (MODEL_GRAPH, OnnxFormatError, encode_varint: also imported from here)
    DIM_PARAM,
    DIM_VALUE,
    GRAPH_INPUT,
    LENGTH_DELIMITED,
    MODEL_GRAPH,
    SHAPE_DIM,
    TENSOR_TYPE_SHAPE,
    TYPE_TENSOR,
    VALUE_TYPE,
    VARINT,
    OnnxFormatError,
    encode_varint,
    length_field,
    message_fields,
    rewrite_field,
)


def with_input_size(model: bytes, height: int, width: int) -> bytes:
    """Return the model with its first graph input's dimensions 2 and 3 (N x C x H x W) fixed to ``height``, ``width``.

    Raises
    ------
    OnnxFormatError
        The bytes are not an ONNX model with a 4-dimensional first input.
    """
    return _with_input_dims(model, encode_varint(DIM_VALUE << 3 | VARINT) + encode_varint(height),
                            encode_varint(DIM_VALUE << 3 | VARINT) + encode_varint(width))


def with_symbolic_input_size(model: bytes) -> bytes:
    """Return the model with its first graph input's height and width symbolic (``height``, ``width``).

    One onnxruntime session then runs a fully convolutional network at any input size, with no session to open
    per size.

    Raises
    ------
    OnnxFormatError
        The bytes are not an ONNX model with a 4-dimensional first input.
    """
    return _with_input_dims(model, length_field(DIM_PARAM, b"height"), length_field(DIM_PARAM, b"width"))


def _with_input_dims(model: bytes, height_dim: bytes, width_dim: bytes) -> bytes:
    """Return the model with the Dimension payloads of its first input's dimensions 2 and 3 replaced."""
    def shape(data: bytes) -> bytes:
        out, index = bytearray(), 0
        for number, wire, start, _, end in message_fields(data):
            if number == SHAPE_DIM and wire == LENGTH_DELIMITED:
                if index in (2, 3):
                    out += length_field(SHAPE_DIM, height_dim if index == 2 else width_dim)
                else:
                    out += data[start:end]
                index += 1
            else:
                out += data[start:end]
        if index != 4:
            raise OnnxFormatError(f"the first input has {index} dimensions, not N x C x H x W")
        return bytes(out)

    def tensor(data: bytes) -> bytes:
        return rewrite_field(data, TENSOR_TYPE_SHAPE, shape, "input shape")

    def value_type(data: bytes) -> bytes:
        return rewrite_field(data, TYPE_TENSOR, tensor, "input tensor type")

    def value_info(data: bytes) -> bytes:
        return rewrite_field(data, VALUE_TYPE, value_type, "input type")

    def graph(data: bytes) -> bytes:
        return rewrite_field(data, GRAPH_INPUT, value_info, "graph input")

    return rewrite_field(bytes(model), MODEL_GRAPH, graph, "graph")
