# SPDX-License-Identifier: Apache-2.0
"""Node parameters: the start-only ones from :mod:`cnn_fct_tracker.node_parameters`, the config dataclasses' fields.

A start-only parameter is declared read-only and checked against its bounds (:func:`declare`); the fields of a
config dataclass are declared writable and kept in sync with a validated config (:class:`ConfigParameters`).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from ..core import config_io
from ..node_parameters import ParameterSpec


def declare(node: Node, name: str, default: Any, description: str, minimum: float | None = None,
            maximum: float | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """Declare one described, read-only parameter, check its value and return it (the override if one was given).

    Read-only because the nodes read these only at start: ``ros2 param set`` is then refused with
    the reason instead of accepted and ignored. Numbers must be finite and within
    ``[minimum, maximum]``, strings one of ``choices`` (when given).

    Raises
    ------
    ValueError
        Naming the node, the parameter, the bounds and the value given.
    """
    bounds = [f">= {minimum}"] if minimum is not None else []
    bounds += [f"<= {maximum}"] if maximum is not None else []
    text = description + (f" ({', '.join(bounds)})" if bounds else "") + " [read at start]"
    value = node.declare_parameter(name, default, ParameterDescriptor(description=text, read_only=True)).value
    where = f"{node.get_name()}: parameter {name}"
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {value}")
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ValueError(f"{where} must be {' and '.join(bounds)}, got {value}")
    if choices is not None and value not in choices:
        raise ValueError(f"{where} must be one of {', '.join(choices)}, got {value!r}")
    return value


def declare_spec(node: Node, spec: ParameterSpec) -> Any:
    """Declare one :class:`~cnn_fct_tracker.node_parameters.ParameterSpec` (see :func:`declare`); return its value."""
    return declare(node, spec.name, spec.default, spec.description, spec.minimum, spec.maximum, spec.choices)


def declare_table(node: Node, table: Mapping[str, ParameterSpec]) -> dict[str, Any]:
    """Declare every spec of a ``node_parameters`` table, in its order; return name -> value."""
    return {name: declare_spec(node, spec) for name, spec in table.items()}


def _ros_value(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


class ConfigParameters:
    """Declares every field of a config dataclass as a described ROS parameter and keeps them in sync.

    Run-time changes (``ros2 param set``) are validated by building a new config; an invalid
    value is refused with the config's own error message and the old value stays.

    Parameters
    ----------
    node : rclpy Node
    config_type : dataclass type
    prefix : str
        Parameter name prefix (``"tracker."``); empty for none.
    on_change : callable(new_config), optional
        Called with a validated change before it is accepted; raising ``ValueError`` or
        ``RuntimeError`` refuses the change with that reason.
    """

    def __init__(self, node: Node, config_type: type, prefix: str = "",
                 on_change: Callable[[Any], None] | None = None) -> None:
        self.node = node
        self.config_type = config_type
        self.prefix = prefix
        self.on_change = on_change
        defaults = config_io.flatten(config_type())
        docs = config_io.flat_field_docs(config_type)
        for name, default in defaults.items():
            descriptor = ParameterDescriptor(description=docs.get(name, name))
            node.declare_parameter(prefix + name, _ros_value(default), descriptor)
        self.names = list(defaults)
        self.config = self._build({n: node.get_parameter(prefix + n).value for n in self.names})
        node.add_on_set_parameters_callback(self._on_set)

    def _build(self, values: dict[str, Any]) -> Any:
        return config_io.build(self.config_type, values)

    def _on_set(self, parameters) -> SetParametersResult:
        mine = {p.name[len(self.prefix):]: p.value for p in parameters
                if p.name.startswith(self.prefix) and p.name[len(self.prefix):] in self.names}
        if not mine:
            return SetParametersResult(successful=True)
        values = config_io.flatten(self.config)
        values.update(mine)
        try:
            new_config = self._build(values)
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        if self.on_change is not None:
            try:
                self.on_change(new_config)
            except (ValueError, RuntimeError) as error:  # e.g. a model file that does not load
                return SetParametersResult(successful=False, reason=str(error))
        self.config = new_config
        return SetParametersResult(successful=True)
