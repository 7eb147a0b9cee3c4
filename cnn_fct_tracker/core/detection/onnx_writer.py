# SPDX-License-Identifier: Apache-2.0
"""Write a small ONNX network (float tensors, int attributes) as protobuf bytes, without the ``onnx`` package.

What :mod:`dense_detector` needs to run its CNN + SVM in onnxruntime: a chain of nodes with float32 weights, one
float input and one float output whose dimensions may be symbolic. Field numbers are onnx.proto3's
(:mod:`.protobuf_wire`); repeated integers are written unpacked, which every protobuf parser reads.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .protobuf_wire import (
    ATTRIBUTE_INT,
    ATTRIBUTE_INTS,
    ATTRIBUTE_NAME,
    ATTRIBUTE_TYPE,
    ATTRIBUTE_TYPE_INT,
    ATTRIBUTE_TYPE_INTS,
    DIM_PARAM,
    DIM_VALUE,
    FLOAT,
    GRAPH_INITIALIZER,
    GRAPH_INPUT,
    GRAPH_NAME,
    GRAPH_NODE,
    GRAPH_OUTPUT,
    MODEL_GRAPH,
    MODEL_IR_VERSION,
    MODEL_OPSET,
    MODEL_PRODUCER,
    NODE_ATTRIBUTE,
    NODE_INPUT,
    NODE_NAME,
    NODE_OP_TYPE,
    NODE_OUTPUT,
    OPSET_DOMAIN,
    OPSET_VERSION,
    SHAPE_DIM,
    TENSOR_DATA_TYPE,
    TENSOR_DIMS,
    TENSOR_NAME,
    TENSOR_RAW_DATA,
    TENSOR_TYPE_ELEM,
    TENSOR_TYPE_SHAPE,
    TYPE_TENSOR,
    VALUE_NAME,
    VALUE_TYPE,
    VARINT,
    encode_varint,
    length_field,
)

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
    return (b"".join(_varint_field(TENSOR_DIMS, int(side)) for side in array.shape)
            + _varint_field(TENSOR_DATA_TYPE, FLOAT) + _text(TENSOR_NAME, name)
            + length_field(TENSOR_RAW_DATA, array.tobytes()))


def node(op_type: str, inputs: Sequence[str], outputs: Sequence[str], name: str = "",
         **attributes: int | Sequence[int]) -> bytes:
    """Return a NodeProto of the default domain; each keyword is an INT or INTS attribute."""
    fields = [_text(NODE_INPUT, each) for each in inputs] + [_text(NODE_OUTPUT, each) for each in outputs]
    fields += [_text(NODE_NAME, name or outputs[0]), _text(NODE_OP_TYPE, op_type)]
    for key, value in attributes.items():
        if isinstance(value, (int, np.integer)):
            body = _text(ATTRIBUTE_NAME, key) + _varint_field(ATTRIBUTE_INT, int(value)) \
                + _varint_field(ATTRIBUTE_TYPE, ATTRIBUTE_TYPE_INT)
        else:
            body = _text(ATTRIBUTE_NAME, key) + b"".join(_varint_field(ATTRIBUTE_INTS, int(v)) for v in value) \
                + _varint_field(ATTRIBUTE_TYPE, ATTRIBUTE_TYPE_INTS)
        fields.append(length_field(NODE_ATTRIBUTE, body))
    return b"".join(fields)


def float_value(name: str, dims: Sequence[int | str | None] | None) -> bytes:
    """Return a ValueInfoProto of a float tensor: each dimension a size, a symbolic name, or None (unknown).

    ``dims`` None: no shape at all (any rank), as :func:`onnx_graph.with_outputs` declares hidden tensors.
    """
    tensor_type = _varint_field(TENSOR_TYPE_ELEM, FLOAT)
    if dims is not None:
        shape = b""
        for dim in dims:
            if dim is None:
                shape += length_field(SHAPE_DIM, b"")
            elif isinstance(dim, str):
                shape += length_field(SHAPE_DIM, _text(DIM_PARAM, dim))
            else:
                shape += length_field(SHAPE_DIM, _varint_field(DIM_VALUE, int(dim)))
        tensor_type += length_field(TENSOR_TYPE_SHAPE, shape)
    return _text(VALUE_NAME, name) + length_field(VALUE_TYPE, length_field(TYPE_TENSOR, tensor_type))


def model(name: str, nodes: Sequence[bytes], initializers: Sequence[bytes], inputs: Sequence[bytes],
          outputs: Sequence[bytes], producer: str = "cnn_fct_tracker") -> bytes:
    """Return a ModelProto (:data:`IR_VERSION`, default-domain :data:`OPSET`) of one graph."""
    graph = (b"".join(length_field(GRAPH_NODE, each) for each in nodes) + _text(GRAPH_NAME, name)
             + b"".join(length_field(GRAPH_INITIALIZER, each) for each in initializers)
             + b"".join(length_field(GRAPH_INPUT, each) for each in inputs)
             + b"".join(length_field(GRAPH_OUTPUT, each) for each in outputs))
    opset = _text(OPSET_DOMAIN, "") + _varint_field(OPSET_VERSION, OPSET)
    return (_varint_field(MODEL_IR_VERSION, IR_VERSION) + _text(MODEL_PRODUCER, producer)
            + length_field(MODEL_GRAPH, graph) + length_field(MODEL_OPSET, opset))
