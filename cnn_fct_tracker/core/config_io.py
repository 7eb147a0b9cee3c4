# SPDX-License-Identifier: Apache-2.0
"""Flat ``name -> value`` views of the per-stage config dataclasses, YAML loading, and a stage's config from both.

Nested dataclasses flatten with dots (``kalman.position_std``), which is also how the nodes
name their ROS parameters, so one YAML file (``/**/<node>: ros__parameters: ...``) configures
both the command line and the nodes, in any namespace; sections are matched to a node as rcl does.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import typing
from collections.abc import Sequence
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


def unknown_keys_message(owner: str, unknown: list[str], known: list[str]) -> str:
    """Return ``owner: unknown parameter(s) [...]`` with the close matches of each (difflib)."""
    hints = []
    for key in unknown:
        close = difflib.get_close_matches(key, known, n=3, cutoff=0.6)
        hints.append(f"{key!r} (did you mean {', '.join(close)}?)" if close else repr(key))
    return f"{owner}: unknown parameter(s) {', '.join(hints)}"


def coerce(owner: str, key: str, field_type: Any, value: Any, default: Any = None, allow_inf: bool = False) -> Any:
    """Convert ``value`` (YAML, a ``--set`` string or a ROS parameter) to ``field_type``, or say why not.

    A list, null, a boolean where a number belongs, a non-integer where an integer belongs, NaN, and an
    infinity (where the default is finite and the field does not say ``allow_inf`` in its metadata: ``1e400``
    in YAML is one) are refused with a ``ValueError`` naming ``owner.key``.
    """
    where = f"{owner}.{key}"
    origin = typing.get_origin(field_type)
    if origin is tuple or field_type is tuple:
        if isinstance(value, str):
            return tuple(v for v in value.split(",") if v)
        if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
            return tuple(value)
        raise ValueError(f"{where}: expected a list of strings, got {value!r}")
    if field_type is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        raise ValueError(f"{where}: {value!r} is not a boolean")
    if field_type is str:
        if isinstance(value, str):
            return value
        raise ValueError(f"{where}: expected a string, got {value!r}")
    if field_type in (int, float):
        number = value
        if isinstance(value, str):
            try:
                number = float(value) if field_type is float else int(value.strip())
            except ValueError:
                try:
                    number = float(value)  # "1e3" for an integer: judged below
                except ValueError:
                    raise ValueError(f"{where}: {value!r} is not a number") from None
        if isinstance(number, bool) or not isinstance(number, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        if math.isnan(number):
            raise ValueError(f"{where}: NaN is not a valid value")
        if math.isinf(number) and not allow_inf and not (isinstance(default, float) and math.isinf(default)):
            raise ValueError(f"{where}: {value!r} is not a finite number")
        if field_type is int:
            if isinstance(number, float) and not number.is_integer():
                raise ValueError(f"{where}: {value!r} is not an integer")
            return int(number)
        return float(number)
    return value


def retired_reasons(config_type: type, keys: Sequence[str]) -> list[str]:
    """Return why each of ``keys`` that ``config_type.RETIRED_KEYS`` lists is no longer a parameter (once each).

    ``RETIRED_KEYS`` maps an earlier version's key, or a section prefix ending in ``.``, to the reason and the key
    that replaced it; keys it does not list give nothing.
    """
    retired: dict[str, str] = getattr(config_type, "RETIRED_KEYS", {})
    reasons = [retired[key] if key in retired else next(
        (f"{key}: {why}" for old, why in retired.items() if old.endswith(".") and key.startswith(old)), None)
        for key in keys]
    return list(dict.fromkeys(reason for reason in reasons if reason))


def build(config_type: type, values: dict[str, Any], prefix: str = "", owner: str | None = None) -> Any:
    """Instantiate ``config_type`` from a flat dict.

    Values are converted with :func:`coerce`; unknown keys (top-level or nested, ``fct.num_featurs``)
    raise ``ValueError`` naming them and their close matches. Errors name the dotted key under ``owner``
    (default: the top-level class), e.g. ``TrackerConfig.fct.num_features``. A key the class lists in its
    ``RETIRED_KEYS`` (``{key or "section.": why}``: an earlier version's name) is refused with that reason.
    """
    owner = owner or config_type.__name__
    if not prefix:
        known = list(flatten(config_type()))
        unknown = sorted(set(values) - set(known))
        reasons = retired_reasons(config_type, unknown)
        if reasons:
            raise ValueError(f"{config_type.__name__}: {'; '.join(reasons)}")
        if unknown:
            raise ValueError(unknown_keys_message(config_type.__name__, unknown, known))
    hints = typing.get_type_hints(config_type)
    kwargs: dict[str, Any] = {}
    for item in dataclasses.fields(config_type):
        key = prefix + item.name
        field_type = hints[item.name]
        if dataclasses.is_dataclass(field_type):
            nested = {k: v for k, v in values.items() if k.startswith(key + ".")}
            kwargs[item.name] = build(field_type, nested, key + ".", owner)
        elif key in values:
            default = item.default if item.default is not dataclasses.MISSING else None
            kwargs[item.name] = coerce(owner, key, field_type, values[key], default,
                                       bool(item.metadata.get("allow_inf", False)))
    try:
        return config_type(**kwargs)
    except ValueError as error:
        if not prefix:
            raise
        # A nested config names itself (FctConfig.num_features); the user wrote the dotted key.
        raise ValueError(str(error).replace(f"{config_type.__name__}.", f"{owner}.{prefix}")) from None


#: What rcl accepts in a params file's node key: name tokens, ``*`` (one token) and ``**`` (any number of tokens).
_NODE_KEY = re.compile(r"/?(\*\*|\*|\w+)(/(\*\*|\*|\w+))*", re.ASCII)


def fully_qualified_name(node_name: str, namespace: str = "") -> str:
    """Return ``/namespace/node_name`` (``node_name`` alone if it is already fully qualified, ``/...``)."""
    if node_name.startswith("/"):
        return node_name
    namespace = namespace.strip("/")
    return f"/{namespace}/{node_name}" if namespace else f"/{node_name}"


def node_key_matches(key: str, fully_qualified: str) -> bool:
    """Tell whether params-file section ``key`` applies to the node ``fully_qualified`` (``/cam0/tracker_node``).

    As rcl matches: a key without a leading ``/`` is taken from the root (``tracker_node`` is
    ``/tracker_node`` and does *not* apply to ``/cam0/tracker_node``), ``*`` stands for one name token
    and ``**`` for any number of them (``/**/tracker_node`` applies in every namespace, ``/**`` to every node).
    """
    tokens = key.lstrip("/").split("/")
    pattern = "".join("(/[^/]+)*" if t == "**" else "/[^/]+" if t == "*" else "/" + re.escape(t) for t in tokens)
    return re.fullmatch(pattern, fully_qualified) is not None


def matching_sections(document: dict, fully_qualified: str, source: str = "parameters file") -> list[str]:
    """Return the keys of the sections of a params-file ``document`` that apply to a node, in file order.

    rcl applies them in that order, so a later section overrides an earlier one (put ``/cam0/tracker_node``
    after ``/**/tracker_node`` for it to win). A key rcl would refuse raises ``ValueError`` naming ``source``.
    """
    keys = []
    for key in document:
        if not isinstance(key, str) or not _NODE_KEY.fullmatch(key):
            raise ValueError(f"{source}: {key!r} is not a node name a params file can have "
                             "(name tokens, '*' or '**', separated by '/')")
        if node_key_matches(key, fully_qualified):
            keys.append(key)
    return keys


def sections_missing_the_node(document: dict, fully_qualified: str, source: str = "parameters file") -> list[str]:
    """Return the keys of the sections that name the node (``.../tracker_node``) if none of them applies to it.

    What a section rcl silently drops looks like: ``tracker_node:`` for ``/cam0/tracker_node``. Sections
    for the same name in other namespaces (``/cam1/tracker_node``) are intended when one of them applies.
    """
    name = fully_qualified.rsplit("/", 1)[-1]
    applying = set(matching_sections(document, fully_qualified, source))
    named = [key for key in document if key.rstrip("/").rsplit("/", 1)[-1] == name]
    return [] if applying & set(named) else named


def _close_to(word: str, target: str, cutoff: float = 0.75) -> bool:
    return word != target and difflib.SequenceMatcher(None, word.lower(), target).ratio() >= cutoff


def _merge(into: dict, values: dict) -> None:
    """Merge nested ``values`` into ``into`` (as rcl merges two sections of one node key: key by key)."""
    for key, value in values.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def params_sections(document: Any, source: str) -> dict[str, dict]:
    """Return ``{node key: {"ros__parameters": {...}}}`` of a parsed params file, refusing what rcl refuses or drops.

    Node names may nest (``cam0: tracker_node: ros__parameters: ...`` is ``cam0/tracker_node``, as rcl reads it).
    Refused, naming ``source`` and the key: a document that is not a mapping; a key close to ``ros__parameters``
    (``ros__parameter``: rcl refuses the file, and its parameters would be ignored); a value before any
    ``ros__parameters``; ``ros__parameters`` that is not a mapping.
    """
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ValueError(f"{source}: expected node sections (`<node>: ros__parameters: ...`), got {document!r}")
    sections: dict[str, dict] = {}

    def walk(mapping: dict, prefix: str) -> None:
        for key, value in mapping.items():
            if not isinstance(key, str):
                raise ValueError(f"{source}: {key!r} is not a node name a params file can have "
                                 "(name tokens, '*' or '**', separated by '/')")
            if key == "ros__parameters" and prefix:
                if not isinstance(value, dict):
                    raise ValueError(f"{source}: section {prefix!r} must be `ros__parameters:` followed by parameters")
                _merge(sections.setdefault(prefix, {"ros__parameters": {}})["ros__parameters"], value)
            elif key == "ros__parameters":
                raise ValueError(f"{source}: ros__parameters needs a node name above it "
                                 "(`/**/tracker_node: ros__parameters: ...`)")
            elif _close_to(key, "ros__parameters"):
                where = f"section {prefix!r}" if prefix else "the top level"
                raise ValueError(f"{source}: {where} has {key!r}, not a node name: did you mean ros__parameters? "
                                 "(rcl refuses the file, and the parameters under it would be ignored)")
            elif isinstance(value, dict):
                walk(value, f"{prefix}/{key.lstrip('/')}" if prefix else key)
            elif not prefix:
                raise ValueError(f"{source}: section {key!r} must be `ros__parameters:` followed by parameters")
            else:
                raise ValueError(f"{source}: {key!r} in section {prefix!r} is a value before any ros__parameters "
                                 f"(write `{prefix}: ros__parameters: {{{key}: ...}}`)")

    walk(document, "")
    return sections


def read_params_document(path: os.PathLike | str, allow_repeated: bool = False,
                         repeated: list | None = None) -> dict:
    """Read a ROS 2 params file as ``{node key: {"ros__parameters": {...}}}`` (:func:`params_sections`).

    Read with :func:`~cnn_fct_tracker.core.strict_yaml.load_yaml`: a key repeated in one mapping (YAML would keep
    its last value without a word) is refused naming it and its lines, unless ``allow_repeated`` (a node, which
    warns instead; the repeats are then appended to ``repeated`` if given). Errors name the file.
    """
    from .strict_yaml import load_yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"parameters file {path} is a folder, not a file" if path.is_dir()
                                else f"parameters file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not a YAML params file (not UTF-8 text: {error.reason} at byte {error.start})") \
            from None
    document, found = load_yaml(text, str(path))
    if found and not allow_repeated:
        more = f" ({len(found) - 1} more)" if len(found) > 1 else ""
        raise ValueError(f"{path}: {found[0].describe()}{more}; YAML would keep only its last value: write it once")
    if repeated is not None:
        repeated.extend(found)
    return params_sections(document, str(path))


def misspelled_sections(document: dict) -> list[tuple[str, str]]:
    """Return ``(node key, node it probably means)`` for the sections whose node name is a near miss of one of ours.

    ``/**/trackr_node`` applies to no node of the package and is ignored without a word by rcl (it may be another
    package's node, so only a name close to one of ours, and not ours plus a suffix, counts).
    """
    from ..node_parameters import NODE_TABLES

    found = []
    for key in document:
        name = str(key).rstrip("/").rsplit("/", 1)[-1]
        if name in NODE_TABLES or name in ("*", "**") or name.startswith(tuple(NODE_TABLES)):
            continue
        close = difflib.get_close_matches(name, NODE_TABLES, n=1, cutoff=0.8)
        if close:
            found.append((str(key), close[0]))
    return found


def misspelled_sections_message(path: os.PathLike | str, found: list[tuple[str, str]]) -> str:
    """``<path>: section '/**/trackr_node' names no node (did you mean tracker_node?); its parameters ...``."""
    named = ", ".join(f"{key!r} names no node of cnn_fct_tracker (did you mean {meant}?)" for key, meant in found)
    return f"{path}: section {named}; its parameters would be ignored"


#: QoS policies a ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameter may set, and their values.
QOS_CHOICES = {"history": ("keep_last", "keep_all", "system_default"),
               "reliability": ("reliable", "best_effort", "system_default", "best_available"),
               "durability": ("volatile", "transient_local", "system_default", "best_available"),
               "liveliness": ("automatic", "manual_by_topic", "system_default", "best_available")}
#: QoS policies whose value is a number: depth (a DDS history holds at most 2**31 - 1) and the durations (ns).
QOS_NUMBERS = {"depth": (1, 2 ** 31 - 1), "deadline": (0, 2 ** 63 - 1), "lifespan": (0, 2 ** 63 - 1),
               "liveliness_lease_duration": (0, 2 ** 63 - 1)}


def qos_override_problem(name: str, value: Any) -> str | None:
    """Return why a ``qos_overrides.*`` parameter would make the node fail (rclpy raises, rmw refuses), or None.

    ``qos_overrides./x/detections.subscription.depth: -3`` ends in an rcl error when the endpoint is made;
    a policy rclpy does not know (``dept``) is ignored without a word: both are named here.
    """
    parts = name[len("qos_overrides."):].rsplit(".", 2)
    if not name.startswith("qos_overrides.") or len(parts) != 3 or not parts[0].startswith("/"):
        return f"{name}: expected qos_overrides.<absolute topic>.<publisher|subscription>.<policy>"
    topic, entity, policy = parts
    if entity in QOS_NUMBERS and entity != "depth":  # rclcpp's nested `deadline: {sec: 1, nsec: 0}`
        return (f"{name}: {entity} is one integer of nanoseconds in rclpy's qos_overrides (e.g. "
                f"qos_overrides.{topic}.<publisher|subscription>.{entity}: 1000000000), not a {policy!r} field")
    if entity.split("_", 1)[0] not in ("publisher", "subscription"):
        return f"{name}: {entity!r} is neither publisher nor subscription"
    policies = [*QOS_CHOICES, *QOS_NUMBERS, "avoid_ros_namespace_conventions"]
    if policy not in policies:
        close = difflib.get_close_matches(policy, policies, n=1)
        return f"{name}: no QoS policy {policy!r}" + (f" (did you mean {close[0]}?)" if close else "")
    if policy in QOS_CHOICES:
        if not isinstance(value, str) or value.lower() not in QOS_CHOICES[policy]:
            return f"{name} must be one of {', '.join(QOS_CHOICES[policy])}, got {value!r}"
    elif policy in QOS_NUMBERS:
        low, high = QOS_NUMBERS[policy]
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            return f"{name} must be an integer in [{low}, {high}], got {value!r}"
    elif not isinstance(value, bool):
        return f"{name} must be true or false, got {value!r}"
    return None


def check_qos_overrides(document: dict, source: str) -> None:
    """Refuse, naming ``source`` and the key, a ``qos_overrides`` value of any section a node could not use."""
    for key, section in document.items():
        values = dict(_walk_flat(section["ros__parameters"]))
        for name, value in values.items():
            if name.startswith("qos_overrides."):
                problem = qos_override_problem(name, value)
                if problem:
                    raise ValueError(f"{source}: section {key!r}: {problem}")


def _walk_flat(params: dict, prefix: str = ""):
    """``(dotted name, value)`` of nested ``ros__parameters``."""
    for key, value in params.items():
        if isinstance(value, dict):
            yield from _walk_flat(value, f"{prefix}{key}.")
        else:
            yield prefix + str(key), value


def check_params_file(path: os.PathLike | str) -> dict:
    """Refuse a params file a graph's nodes could not start with, or would read differently than meant; return it.

    Not YAML, a repeated key, ``ros__parameters`` misspelled, a section whose node name is a near miss of one of
    ours (:func:`misspelled_sections`), a QoS override out of range (:func:`qos_override_problem`): a
    ``ValueError`` naming the file and the key.
    """
    document = read_params_document(path)
    found = misspelled_sections(document)
    if found:
        raise ValueError(misspelled_sections_message(path, found))
    check_qos_overrides(document, str(path))
    return document


def load_yaml_parameters(path: os.PathLike | str, node_name: str, namespace: str = "") -> dict[str, Any]:
    """Read the ``ros__parameters`` a node gets from a ROS 2 params file, flattened with dots.

    Every section that applies to the node counts, as rcl applies them: plain (``tracker_node``),
    wildcard (``/**/tracker_node``, ``/**``) and namespaced (``/cam0/tracker_node``) keys, a later
    section overriding an earlier one key by key (see :func:`matching_sections`).

    Parameters
    ----------
    path : path of the params file
    node_name : str
        The node's name (``tracker_node``) or its fully qualified name (``/cam0/tracker_node``).
    namespace : str
        The node's namespace when ``node_name`` is not fully qualified; the root by default.

    Raises
    ------
    ValueError
        The file is not valid YAML, a key is not a node name, a section is not ``ros__parameters: {...}``, or
        sections name the node but none applies to it (:func:`sections_missing_the_node`; rcl would drop them).
    """
    document = read_params_document(path)
    fqn = fully_qualified_name(node_name, namespace)
    missing = sections_missing_the_node(document, fqn, str(path))
    if missing:
        raise ValueError(f"{path}: no section applies to {fqn}, only {', '.join(map(repr, missing))} (keys are "
                         f"matched against the fully qualified name; '/**/{fqn.rsplit('/', 1)[-1]}' applies in every "
                         "namespace): give the node's namespace")
    flat: dict[str, Any] = {}
    for key in matching_sections(document, fqn, str(path)):
        flat.update(_walk_flat(document[key]["ros__parameters"]))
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
    """Return a ROS 2 params file with one ``/**/<node>: ros__parameters:`` section per config instance.

    The ``/**/`` wildcard makes each section apply to the node in every namespace (rcl matches a
    plain ``tracker_node:`` against ``/tracker_node`` only), so one file serves ``namespace:=cam0`` too.
    """
    document = {f"/**/{node}": {"ros__parameters": nest(flatten(config))} for node, config in stages.items()}
    return header + yaml.safe_dump(document, sort_keys=False)


# -- a stage's config from a params file and NAME=VALUE overrides (what the command line and the lab read) -----------
def params_file_values(path: os.PathLike | str, config_type: type, node_name: str) -> dict[str, Any]:
    """Return the fields of ``config_type`` that the ``node_name`` section(s) of a params file set.

    The section may hold more than the config's fields: the node's own parameters and rclpy's
    (:func:`cnn_fct_tracker.node_parameters.node_only_names`), its parameter families (``qos_overrides.``, ...)
    and, for ``detection_node``, its ``segmentation.<SegmentationConfig field>`` keys; those are left out.

    Raises
    ------
    ValueError
        Naming the file, the section and every other key (with its close matches): a typo rcl would ignore; a
        section whose node name is a near miss of one of ours (``trackr_node``, :func:`misspelled_sections`).
    """
    from ..node_parameters import NODE_PREFIXES, node_only_names

    misspelled = misspelled_sections(read_params_document(path))
    if misspelled:
        raise ValueError(misspelled_sections_message(path, misspelled))
    values = load_yaml_parameters(path, node_name)
    known = set(flatten(config_type()))
    allowed = known | node_only_names(node_name)
    if node_name == "detection_node":
        from .detection.segmentation import SegmentationConfig

        allowed |= {f"segmentation.{key}" for key in flatten(SegmentationConfig())}
    prefixes = NODE_PREFIXES.get(node_name, ())
    unknown = sorted(key for key in values if key not in allowed and not key.startswith(prefixes))
    reasons = retired_reasons(config_type, unknown)  # an older version's key: say what replaced it
    if reasons:
        raise ValueError(f"{path} [{node_name}]: {'; '.join(reasons)}")
    if unknown:
        raise ValueError(unknown_keys_message(f"{path} [{node_name}]", unknown, sorted(allowed)))
    return {key: value for key, value in values.items() if key in known}


def stage_config(config_type: type, node_name: str, params_file: os.PathLike | str | None,
                 overrides: Sequence[str] = ()) -> Any:
    """Return ``config_type`` from the ``node_name`` section of ``params_file`` (if any), then ``NAME=VALUE``s.

    The file is checked alone first, so that its errors name it (a node reads it alone too); an override
    replaces the file's value of its key.

    Raises
    ------
    ValueError
        A key that is not a parameter, a value of the wrong type or out of range, an override without ``=``.
    """
    values: dict[str, Any] = {}
    if params_file:
        values.update(params_file_values(params_file, config_type, node_name))
        try:
            build(config_type, values)
        except ValueError as error:
            raise ValueError(f"{params_file} [{node_name}]: {error}") from None
    for assignment in overrides:
        if "=" not in assignment:
            raise ValueError(f"expected NAME=VALUE, got {assignment!r}")
        key, value = assignment.split("=", 1)
        values[key] = value
    return build(config_type, values)


def tracker_config_from(params_file: os.PathLike | str | None = None, components: str | None = None,
                        reid_model: os.PathLike | str | None = None, overrides: Sequence[str] = ()) -> Any:
    """Return the ``TrackerConfig`` of a params file's ``tracker_node`` section, components, re-ID model, overrides.

    Parameters
    ----------
    params_file : ROS 2 params file, or None for the defaults
    components : comma list of :data:`cnn_fct_tracker.core.tracking.components.COMPONENTS`, or None (as configured)
    reid_model : the cnn component's appearance model (``embedding.model_path``), or None (as configured)
    overrides : ``NAME=VALUE`` tracker parameters, applied last
    """
    from .tracking.components import components_overrides
    from .tracking.tracker import TrackerConfig

    reid = [f"embedding.model_path={reid_model}"] if reid_model else []
    return stage_config(TrackerConfig, "tracker_node", params_file,
                        components_overrides(components) + reid + list(overrides))


def detector_config_from(params_file: os.PathLike | str | None = None, backend: str = "public",
                         model: os.PathLike | str | None = None, overrides: Sequence[str] = ()) -> Any:
    """Return the ``DetectorConfig`` of a params file's ``detection_node`` section, a backend, a model, overrides.

    ``backend`` and ``model`` (``model_path``, if given) replace the file's; ``overrides`` (``NAME=VALUE``) come last.
    """
    from .detection.detectors import DetectorConfig

    chosen = [f"backend={backend}"] + ([f"model_path={model}"] if model else [])
    return stage_config(DetectorConfig, "detection_node", params_file, chosen + list(overrides))
