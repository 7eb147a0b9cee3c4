# SPDX-License-Identifier: Apache-2.0
"""The protobuf wire format, read and written field by field: what the ONNX rewrites need, without ``protobuf``.

A message is a run of fields, each a key varint (``number << 3 | wire type``) then its payload. Only what
:mod:`.onnx_input`, :mod:`.onnx_graph` and :mod:`.onnx_writer` use is here: walking a message's fields, writing
a length-delimited field, replacing one field's payload, and the onnx.proto3 field numbers they share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

#: Wire types of protobuf keys.
VARINT, FIXED64, LENGTH_DELIMITED, FIXED32 = 0, 1, 2, 5

# Field numbers of onnx.proto3 that the ONNX readers and writers here use (onnx_input, onnx_graph, onnx_writer):
# ModelProto, OperatorSetIdProto, GraphProto, NodeProto, AttributeProto (and its type enum), TensorProto,
# ValueInfoProto, TypeProto (.Tensor), TensorShapeProto (.Dimension); TensorProto.FLOAT.
MODEL_IR_VERSION, MODEL_PRODUCER, MODEL_GRAPH, MODEL_OPSET = 1, 2, 7, 8
OPSET_DOMAIN, OPSET_VERSION = 1, 2
GRAPH_NODE, GRAPH_NAME, GRAPH_INITIALIZER, GRAPH_INPUT, GRAPH_OUTPUT = 1, 2, 5, 11, 12
NODE_INPUT, NODE_OUTPUT, NODE_NAME, NODE_OP_TYPE, NODE_ATTRIBUTE = 1, 2, 3, 4, 5
ATTRIBUTE_NAME, ATTRIBUTE_INT, ATTRIBUTE_INTS, ATTRIBUTE_TYPE = 1, 3, 8, 20
ATTRIBUTE_TYPE_INT, ATTRIBUTE_TYPE_INTS = 2, 7
TENSOR_DIMS, TENSOR_DATA_TYPE, TENSOR_NAME, TENSOR_RAW_DATA = 1, 2, 8, 9
VALUE_NAME, VALUE_TYPE, TYPE_TENSOR, TENSOR_TYPE_ELEM, TENSOR_TYPE_SHAPE = 1, 2, 1, 1, 2
SHAPE_DIM, DIM_VALUE, DIM_PARAM = 1, 1, 2
FLOAT = 1


class OnnxFormatError(ValueError):
    """The bytes are not the protobuf an ONNX model is, where the input shape is looked for."""


def read_varint(data: bytes, position: int) -> tuple[int, int]:
    """Return the varint at ``position`` of ``data`` and the position after it."""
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
    """Return ``value`` (>= 0) as a protobuf varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def message_fields(data: bytes) -> Iterator[tuple[int, int, int, int, int]]:
    """Yield ``(number, wire type, start, payload start, end)`` of each field of a message."""
    position = 0
    while position < len(data):
        start = position
        key, position = read_varint(data, position)
        number, wire = key >> 3, key & 7
        if wire == VARINT:
            _, position = read_varint(data, position)
            payload = start  # not used for varints
        elif wire == LENGTH_DELIMITED:
            length, payload = read_varint(data, position)
            position = payload + length
        elif wire in (FIXED64, FIXED32):
            payload = position
            position += 8 if wire == FIXED64 else 4
        else:
            raise OnnxFormatError(f"unsupported protobuf wire type {wire}")
        if position > len(data):
            raise OnnxFormatError("field runs past the end of its message")
        yield number, wire, start, payload, position


def length_field(number: int, payload: bytes) -> bytes:
    """Return a length-delimited field ``number`` holding ``payload``."""
    return encode_varint(number << 3 | LENGTH_DELIMITED) + encode_varint(len(payload)) + payload


def rewrite_field(data: bytes, number: int, change: Callable[[bytes], bytes], what: str) -> bytes:
    """Return ``data`` with its first length-delimited field ``number``'s payload replaced by ``change(payload)``."""
    for field_number, wire, start, payload, end in message_fields(data):
        if field_number == number and wire == LENGTH_DELIMITED:
            return data[:start] + length_field(number, change(data[payload:end])) + data[end:]
    raise OnnxFormatError(f"no {what} found")
