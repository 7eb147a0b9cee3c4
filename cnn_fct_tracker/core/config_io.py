# SPDX-License-Identifier: Apache-2.0
"""Flat ``name -> value`` views of the per-stage config dataclasses, and YAML loading.

Nested dataclasses flatten with dots (``kalman.position_std``), which is also how the nodes
name their ROS parameters, so one YAML file (``<node>: ros__parameters: ...``) configures
both the command line and the nodes.
"""

from __future__ import annotations

import dataclasses
import os
import typing
from pathlib import Path
from typing import Any

import yaml


def flatten(config: Any, prefix: str = "") -> dict[str, Any]:
    """Flat dict of a (nested) dataclass instance: ``{"a": 1, "kalman.position_std": 0.05}``."""
    out: dict[str, Any] = {}
    for item in dataclasses.fields(config):
        value = getattr(config, item.name)
        key = prefix + item.name
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, key + "."))
        elif isinstance(value, tuple):
            out[key] = list(value)
        else:
            out[key] = value
    return out


def field_docs(config_type: type) -> dict[str, str]:
    """Per-field descriptions parsed from the class docstring's ``Attributes`` section."""
    docs: dict[str, str] = {}
    lines = (config_type.__doc__ or "").splitlines()
    names = {f.name for f in dataclasses.fields(config_type)}
    current = None
    for raw in lines:
        stripped = raw.strip()
        head = stripped.split(" : ")[0]
        candidates = [n.strip() for n in head.split(",")]
        if " : " in stripped and all(c in names for c in candidates):
            current = candidates
            for c in candidates:
                docs[c] = ""
        elif current and stripped and raw.startswith(" " * 8):
            for c in current:
                docs[c] = (docs[c] + " " + stripped).strip()
        elif not stripped:
            current = None if current and all(docs[c] for c in current) else current
    return docs


def flat_field_docs(config_type: type, prefix: str = "") -> dict[str, str]:
    """:func:`field_docs` of a dataclass and its nested dataclasses, keyed like :func:`flatten`."""
    hints = typing.get_type_hints(config_type)
    docs = {prefix + name: text for name, text in field_docs(config_type).items()}
    for item in dataclasses.fields(config_type):
        if dataclasses.is_dataclass(hints[item.name]):
            docs.update(flat_field_docs(hints[item.name], f"{prefix}{item.name}."))
    return docs


def build(config_type: type, values: dict[str, Any], prefix: str = "") -> Any:
    """Instantiate ``config_type`` from a flat dict; unknown keys raise ``ValueError`` naming them."""
    hints = typing.get_type_hints(config_type)
    kwargs: dict[str, Any] = {}
    consumed = set()
    for item in dataclasses.fields(config_type):
        key = prefix + item.name
        field_type = hints[item.name]
        if dataclasses.is_dataclass(field_type):
            nested = {k: v for k, v in values.items() if k.startswith(key + ".")}
            consumed.update(nested)
            kwargs[item.name] = build(field_type, nested, key + ".")
        elif key in values:
            consumed.add(key)
            value = values[key]
            origin = typing.get_origin(field_type)
            if origin is tuple or field_type is tuple:
                value = tuple(value) if not isinstance(value, str) else tuple(
                    v for v in value.split(",") if v)
            elif field_type is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            elif field_type is float and isinstance(value, str):
                value = float(value)
            elif field_type is int and isinstance(value, str):
                value = int(value)
            elif field_type is bool and isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(f"{config_type.__name__}.{item.name}: {value!r} is not a boolean")
                value = value.lower() in ("true", "1")
            kwargs[item.name] = value
    if not prefix:
        unknown = sorted(set(values) - consumed)
        if unknown:
            raise ValueError(f"{config_type.__name__}: unknown parameter(s) {unknown}")
    return config_type(**kwargs)


def load_yaml_parameters(path: os.PathLike | str, node_name: str) -> dict[str, Any]:
    """Read the ``ros__parameters`` of ``node_name`` in a ROS 2 params file, flattened with dots."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"parameters file not found: {path}")
    with open(path, encoding="utf-8") as handle:
        try:
            document = yaml.safe_load(handle) or {}
        except yaml.YAMLError as error:
            raise ValueError(f"{path}: not valid YAML ({error})") from error
    section = document.get(node_name) or document.get("/**") or {}
    params = section.get("ros__parameters", {}) if isinstance(section, dict) else {}
    flat: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            else:
                flat[prefix + key] = value

    walk(params, "")
    return flat


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Inverse of the dotted flattening: ``{"a.b": 1}`` -> ``{"a": {"b": 1}}``."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        level = out
        *parents, leaf = key.split(".")
        for parent in parents:
            level = level.setdefault(parent, {})
        level[leaf] = value
    return out


def params_file_text(stages: dict[str, Any], header: str = "") -> str:
    """Return a ROS 2 params file with one ``<node>: ros__parameters:`` section per config instance."""
    document = {node: {"ros__parameters": nest(flatten(config))} for node, config in stages.items()}
    return header + yaml.safe_dump(document, sort_keys=False)
