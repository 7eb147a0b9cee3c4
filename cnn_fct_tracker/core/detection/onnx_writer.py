# SPDX-License-Identifier: Apache-2.0
"""Write a small ONNX network (float tensors, int attributes) as protobuf bytes, without the ``onnx`` package.

What :mod:`dense_detector` needs to run its CNN + SVM in onnxruntime: a chain of nodes with float32 weights, one
float input and one float output whose dimensions may be symbolic. Field numbers are onnx.proto3's; repeated
integers are written unpacked, which every protobuf parser reads.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .protobuf_wire import VARINT, encode_varint, length_field

#: onnx.proto3 field numbers: ModelProto, OperatorSetIdProto, GraphProto, NodeProto, AttributeProto, TensorProto,
#: ValueInfoProto, TypeProto (.Tensor), TensorShapeProto (.Dimension).
_MODEL_IR_VERSION, _MODEL_PRODUCER, _MODEL_GRAPH, _MODEL_OPSET = 1, 2, 7, 8
_OPSET_DOMAIN, _OPSET_VERSION = 1, 2
_GRAPH_NODE, _GRAPH_NAME, _GRAPH_INITIALIZER, _GRAPH_INPUT, _GRAPH_OUTPUT = 1, 2, 5, 11, 12
_NODE_INPUT, _NODE_OUTPUT, _NODE_NAME, _NODE_OP_TYPE, _NODE_ATTRIBUTE = 1, 2, 3, 4, 5
_ATTRIBUTE_NAME, _ATTRIBUTE_INT, _ATTRIBUTE_INTS, _ATTRIBUTE_TYPE = 1, 3, 8, 20
_ATTRIBUTE_TYPE_INT, _ATTRIBUTE_TYPE_INTS = 2, 7
_TENSOR_DIMS, _TENSOR_DATA_TYPE, _TENSOR_NAME, _TENSOR_RAW_DATA = 1, 2, 8, 9
_VALUE_NAME, _VALUE_TYPE, _TYPE_TENSOR, _TENSOR_TYPE_ELEM, _TENSOR_TYPE_SHAPE = 1, 2, 1, 1, 2
_SHAPE_DIM, _DIM_VALUE, _DIM_PARAM = 1, 1, 2
_FLOAT = 1
#: The IR version and default-domain opset written (onnxruntime 1.16 and later read both).
IR_VERSION, OPSET = 8, 17


def _varint_field(number: int, value: int) -> bytes:
    if value < 0:
        raise ValueError(f"onnx_writer: field {number} got {value}; only non-negative integers are written")
    return encode_varint(number << 3 | VARINT) + encode_varint(value)


def _text(number: int, text: str) -> bytes:
    return length_field(number, text.encode())


def float_tensor(name: str, values: np.ndarray) -> bytes:
    """Return a TensorProto ``name`` holding ``values`` as float32 (little-endian raw data)."""
    array = np.ascontiguousarray(values, dtype="<f4")
    return (b"".join(_varint_field(_TENSOR_DIMS, int(side)) for side in array.shape)
            + _varint_field(_TENSOR_DATA_TYPE, _FLOAT) + _text(_TENSOR_NAME, name)
            + length_field(_TENSOR_RAW_DATA, array.tobytes()))


def node(op_type: str, inputs: Sequence[str], outputs: Sequence[str], name: str = "",
         **attributes: int | Sequence[int]) -> bytes:
    """Return a NodeProto of the default domain; each keyword is an INT or INTS attribute."""
    fields = [_text(_NODE_INPUT, each) for each in inputs] + [_text(_NODE_OUTPUT, each) for each in outputs]
    fields += [_text(_NODE_NAME, name or outputs[0]), _text(_NODE_OP_TYPE, op_type)]
    for key, value in attributes.items():
        if isinstance(value, (int, np.integer)):
            body = _text(_ATTRIBUTE_NAME, key) + _varint_field(_ATTRIBUTE_INT, int(value)) \
                + _varint_field(_ATTRIBUTE_TYPE, _ATTRIBUTE_TYPE_INT)
        else:
            body = _text(_ATTRIBUTE_NAME, key) + b"".join(_varint_field(_ATTRIBUTE_INTS, int(v)) for v in value) \
                + _varint_field(_ATTRIBUTE_TYPE, _ATTRIBUTE_TYPE_INTS)
        fields.append(length_field(_NODE_ATTRIBUTE, body))
    return b"".join(fields)


def float_value(name: str, dims: Sequence[int | str | None]) -> bytes:
    """Return a ValueInfoProto of a float tensor: each dimension a size, a symbolic name, or None (unknown)."""
    shape = b""
    for dim in dims:
        if dim is None:
            shape += length_field(_SHAPE_DIM, b"")
        elif isinstance(dim, str):
            shape += length_field(_SHAPE_DIM, _text(_DIM_PARAM, dim))
        else:
            shape += length_field(_SHAPE_DIM, _varint_field(_DIM_VALUE, int(dim)))
    tensor_type = _varint_field(_TENSOR_TYPE_ELEM, _FLOAT) + length_field(_TENSOR_TYPE_SHAPE, shape)
    return _text(_VALUE_NAME, name) + length_field(_VALUE_TYPE, length_field(_TYPE_TENSOR, tensor_type))


def model(name: str, nodes: Sequence[bytes], initializers: Sequence[bytes], inputs: Sequence[bytes],
          outputs: Sequence[bytes], producer: str = "cnn_fct_tracker") -> bytes:
    """Return a ModelProto (:data:`IR_VERSION`, default-domain :data:`OPSET`) of one graph."""
    graph = (b"".join(length_field(_GRAPH_NODE, each) for each in nodes) + _text(_GRAPH_NAME, name)
             + b"".join(length_field(_GRAPH_INITIALIZER, each) for each in initializers)
             + b"".join(length_field(_GRAPH_INPUT, each) for each in inputs)
             + b"".join(length_field(_GRAPH_OUTPUT, each) for each in outputs))
    opset = _text(_OPSET_DOMAIN, "") + _varint_field(_OPSET_VERSION, OPSET)
    return (_varint_field(_MODEL_IR_VERSION, IR_VERSION) + _text(_MODEL_PRODUCER, producer)
            + length_field(_MODEL_GRAPH, graph) + length_field(_MODEL_OPSET, opset))
