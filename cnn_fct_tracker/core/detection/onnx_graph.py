# SPDX-License-Identifier: Apache-2.0
"""Read an ONNX network's nodes and expose hidden tensors as outputs, without the ``onnx`` package.

onnxruntime returns only a graph's declared outputs. The ``cnn_svm_pretrained`` detector
(:mod:`pretrained_svm`) needs the last hidden feature maps of a YOLOX network, the inputs of its
output convolutions: :func:`with_outputs` declares them as graph outputs (``GraphProto.output``,
float tensors of unknown shape, which onnxruntime accepts), and :func:`yolox_feature_layers` finds
them in a YOLOX export by the structure every YOLOX head has. Every other byte is copied unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

from .onnx_writer import float_value
from .protobuf_wire import (
    GRAPH_NODE,
    GRAPH_OUTPUT,
    LENGTH_DELIMITED,
    MODEL_GRAPH,
    NODE_INPUT,
    NODE_OP_TYPE,
    NODE_OUTPUT,
    VALUE_NAME,
    OnnxFormatError,
    length_field,
    message_fields,
    rewrite_field,
)


@dataclass(frozen=True)
class Node:
    """One node of the graph: its operator and the names of its input and output tensors."""

    op_type: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def _strings(data: bytes, number: int) -> list[str]:
    try:
        return [data[payload:end].decode() for field, wire, _, payload, end in message_fields(data)
                if field == number and wire == LENGTH_DELIMITED]
    except UnicodeDecodeError as error:
        raise OnnxFormatError(f"a tensor or operator name is not UTF-8 ({error})") from error


def _graph(model: bytes) -> bytes:
    for number, wire, _, payload, end in message_fields(bytes(model)):
        if number == MODEL_GRAPH and wire == LENGTH_DELIMITED:
            return bytes(model)[payload:end]
    raise OnnxFormatError("no graph found")


def graph_nodes(model: bytes) -> list[Node]:
    """Return the nodes of the model's main graph, in file (topological) order.

    Raises
    ------
    OnnxFormatError
        The bytes are not the protobuf of an ONNX model.
    """
    graph, nodes = _graph(model), []
    for number, wire, _, payload, end in message_fields(graph):
        if number == GRAPH_NODE and wire == LENGTH_DELIMITED:
            body = graph[payload:end]
            op_type = _strings(body, NODE_OP_TYPE)
            nodes.append(Node(op_type[0] if op_type else "", tuple(_strings(body, NODE_INPUT)),
                              tuple(_strings(body, NODE_OUTPUT))))
    return nodes


def graph_outputs(model: bytes) -> list[str]:
    """Return the names of the model's declared outputs."""
    graph = _graph(model)
    return [_strings(graph[payload:end], VALUE_NAME)[0] for number, wire, _, payload, end in message_fields(graph)
            if number == GRAPH_OUTPUT and wire == LENGTH_DELIMITED]


def with_outputs(model: bytes, names: list[str]) -> bytes:
    """Return the model with ``names`` declared as float outputs after its own outputs (none declared twice).

    Raises
    ------
    OnnxFormatError
        The bytes are not an ONNX model, or a name is no node's output.
    """
    produced = {name for node in graph_nodes(model) for name in node.outputs}
    missing = [name for name in names if name not in produced]
    if missing:
        raise OnnxFormatError(f"no node of the network outputs {missing}")
    declared = set(graph_outputs(model))
    extra = b"".join(length_field(GRAPH_OUTPUT, float_value(name, None))
                     for name in dict.fromkeys(names) if name not in declared)
    return rewrite_field(bytes(model), MODEL_GRAPH, lambda graph: graph + extra, "graph")


def yolox_feature_layers(model: bytes) -> tuple[list[str], list[str]]:
    """Find the classification and regression features of each level of a YOLOX export's head, finest first.

    Each level of a YOLOX head ends in ``Concat(reg_conv(r), Sigmoid(obj_conv(r)), Sigmoid(cls_conv(c)))``:
    ``c`` is the last hidden map of the classification branch, ``r`` of the regression branch.

    Returns
    -------
    (classification names, regression names), one per level (3 for strides 8, 16, 32)

    Raises
    ------
    OnnxFormatError
        Not an ONNX model, or no YOLOX head found in it.
    """
    nodes = graph_nodes(model)
    producer = {name: node for node in nodes for name in node.outputs}

    def conv_input(name: str, through_sigmoid: bool) -> str | None:
        node = producer.get(name)
        if through_sigmoid:
            if node is None or node.op_type != "Sigmoid":
                return None
            node = producer.get(node.inputs[0])
        return node.inputs[0] if node is not None and node.op_type == "Conv" and node.inputs else None

    classification, regression = [], []
    for node in nodes:
        if node.op_type != "Concat" or len(node.inputs) != 3:
            continue
        reg, obj, cls = conv_input(node.inputs[0], False), conv_input(node.inputs[1], True), \
            conv_input(node.inputs[2], True)
        if reg is not None and reg == obj and cls is not None:
            classification.append(cls)
            regression.append(reg)
    if not classification:
        raise OnnxFormatError("no YOLOX head found (Concat of a box convolution, a sigmoid objectness and a "
                              "sigmoid class convolution per level)")
    return classification, regression
