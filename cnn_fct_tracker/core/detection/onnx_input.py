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

from collections.abc import Callable, Iterator

# Field numbers of onnx.proto3 (stable since IR version 3).
_MODEL_GRAPH, _GRAPH_INPUT, _VALUE_INFO_TYPE, _TYPE_TENSOR, _TENSOR_SHAPE, _SHAPE_DIM, _DIM_VALUE = 7, 11, 2, 1, 2, 1, 1
_VARINT, _FIXED64, _LENGTH, _FIXED32 = 0, 1, 2, 5


class OnnxFormatError(ValueError):
    """The bytes are not the protobuf an ONNX model is, where the input shape is looked for."""


def _varint(data: bytes, position: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if position >= len(data):
            raise OnnxFormatError("truncated varint")
        byte = data[position]
        position += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, position
        shift += 7
        if shift > 63:
            raise OnnxFormatError("varint longer than 64 bits")


def encode_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _fields(data: bytes) -> Iterator[tuple[int, int, int, int, int]]:
    """Yield ``(number, wire type, start, payload start, end)`` of each field of a message."""
    position = 0
    while position < len(data):
        start = position
        key, position = _varint(data, position)
        number, wire = key >> 3, key & 7
        if wire == _VARINT:
            _, position = _varint(data, position)
            payload = start  # not used for varints
        elif wire == _LENGTH:
            length, payload = _varint(data, position)
            position = payload + length
        elif wire in (_FIXED64, _FIXED32):
            payload = position
            position += 8 if wire == _FIXED64 else 4
        else:
            raise OnnxFormatError(f"unsupported protobuf wire type {wire}")
        if position > len(data):
            raise OnnxFormatError("field runs past the end of its message")
        yield number, wire, start, payload, position


def _length_field(number: int, payload: bytes) -> bytes:
    return encode_varint(number << 3 | _LENGTH) + encode_varint(len(payload)) + payload


def _rewrite(data: bytes, number: int, change: Callable[[bytes], bytes], what: str) -> bytes:
    """Return ``data`` with its first length-delimited field ``number``'s payload replaced by ``change(payload)``."""
    for field_number, wire, start, payload, end in _fields(data):
        if field_number == number and wire == _LENGTH:
            return data[:start] + _length_field(number, change(data[payload:end])) + data[end:]
    raise OnnxFormatError(f"no {what} found")


def with_input_size(model: bytes, height: int, width: int) -> bytes:
    """Return the model with its first graph input's dimensions 2 and 3 (N x C x H x W) fixed to ``height``, ``width``.

    Raises
    ------
    OnnxFormatError
        The bytes are not an ONNX model with a 4-dimensional first input.
    """
    def shape(data: bytes) -> bytes:
        out, index = bytearray(), 0
        for number, wire, start, _, end in _fields(data):
            if number == _SHAPE_DIM and wire == _LENGTH:
                if index in (2, 3):
                    value = height if index == 2 else width
                    out += _length_field(_SHAPE_DIM, encode_varint(_DIM_VALUE << 3 | _VARINT) + encode_varint(value))
                else:
                    out += data[start:end]
                index += 1
            else:
                out += data[start:end]
        if index != 4:
            raise OnnxFormatError(f"the first input has {index} dimensions, not N x C x H x W")
        return bytes(out)

    def tensor(data: bytes) -> bytes:
        return _rewrite(data, _TENSOR_SHAPE, shape, "input shape")

    def value_type(data: bytes) -> bytes:
        return _rewrite(data, _TYPE_TENSOR, tensor, "input tensor type")

    def value_info(data: bytes) -> bytes:
        return _rewrite(data, _VALUE_INFO_TYPE, value_type, "input type")

    def graph(data: bytes) -> bytes:
        return _rewrite(data, _GRAPH_INPUT, value_info, "graph input")

    return _rewrite(bytes(model), _MODEL_GRAPH, graph, "graph")
