# SPDX-License-Identifier: Apache-2.0
r"""YAML read strictly: a key repeated in one mapping is found (PyYAML keeps its last value without a word).

Every params file the package reads goes through :func:`load_yaml` (``config_io.read_params_document``): the
command line refuses a repeated key, a node warns about it (rcl, too, keeps the last value). A syntax error is
one line naming the file, the line and the column.

Example
-------
>>> data, repeated = load_yaml("a:\n  b: 1\n  b: 2\n", "x.yaml")
>>> data, [r.describe() for r in repeated]
({'a': {'b': 2}}, ["key 'b' of a is repeated (lines 2 and 3)"])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

_MERGE_TAG = "tag:yaml.org,2002:merge"


@dataclass(frozen=True)
class RepeatedKey:
    """A key that appears more than once in one YAML mapping.

    Attributes
    ----------
    path : tuple of str
        The keys of the mappings above it, outermost first (``("/**/tracker_node", "ros__parameters")``).
    key : str
    lines : tuple of int
        Where it appears, 1-based.
    """

    path: tuple[str, ...]
    key: str
    lines: tuple[int, ...]

    def describe(self) -> str:
        """Return ``key 'b' of a is repeated (lines 2 and 3)``."""
        where = f" of {'.'.join(self.path)}" if self.path else ""
        lines = ", ".join(map(str, self.lines[:-1])) + f" and {self.lines[-1]}"
        return f"key {self.key!r}{where} is repeated (lines {lines})"

    @property
    def section(self) -> str:
        """The params-file node key it is under (its nested names joined by ``/``), or itself at the top."""
        names = list(self.path) + [self.key]
        if "ros__parameters" in names:
            names = names[:names.index("ros__parameters")]
        return "/".join(name.strip("/") for name in names if name.strip("/")) if len(names) > 1 else names[0]


def repeated_keys(root: yaml.Node) -> list[RepeatedKey]:
    """Return the keys repeated within any one mapping of a composed YAML document, in line order.

    Merge keys (``<<: *base``) are not keys of their own; a node reached twice through aliases is looked at once.
    """
    found, stack, visited = [], [(root, ())], set()
    while stack:
        node, path = stack.pop()
        if id(node) in visited:
            continue
        visited.add(id(node))
        if isinstance(node, yaml.MappingNode):
            lines: dict[str, list[int]] = {}
            for key_node, value_node in node.value:
                scalar = isinstance(key_node, yaml.ScalarNode) and key_node.tag != _MERGE_TAG
                if scalar:
                    lines.setdefault(key_node.value, []).append(key_node.start_mark.line + 1)
                stack.append((value_node, path + ((key_node.value,) if scalar else ("?",))))
            found += [RepeatedKey(path, key, tuple(at)) for key, at in lines.items() if len(at) > 1]
        elif isinstance(node, yaml.SequenceNode):
            stack += [(item, path + (f"[{index}]",)) for index, item in enumerate(node.value)]
    return sorted(found, key=lambda repeated: repeated.lines)


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader that also records, in ``repeated``, the keys repeated in one mapping."""

    def __init__(self, stream) -> None:
        super().__init__(stream)
        self.repeated: list[RepeatedKey] = []

    def construct_document(self, node: yaml.Node) -> Any:
        self.repeated = repeated_keys(node)
        return super().construct_document(node)


def error_text(error: yaml.YAMLError) -> str:
    """One line for a PyYAML error: ``line 2, column 5: expected ',' or ']', but got ':'``."""
    if isinstance(error, yaml.MarkedYAMLError) and error.problem_mark is not None:
        mark = error.problem_mark
        context = f" ({error.context})" if error.context else ""
        return " ".join(f"line {mark.line + 1}, column {mark.column + 1}: {error.problem}{context}".split())
    return " ".join(str(error).split())


def load_yaml(text: str, source: str) -> tuple[Any, list[RepeatedKey]]:
    """Parse one YAML document safely; return it and the keys repeated in it.

    Raises
    ------
    ValueError
        ``<source>: not valid YAML (line L, column C: ...)``, on one line.
    """
    loader = UniqueKeyLoader(text)
    try:
        return loader.get_single_data(), loader.repeated
    except yaml.YAMLError as error:
        raise ValueError(f"{source}: not valid YAML ({error_text(error)})") from None
    finally:
        loader.dispose()
