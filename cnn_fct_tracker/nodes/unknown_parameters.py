# SPDX-License-Identifier: Apache-2.0
"""Parameters set for a node that it does not use, warned about at start (:func:`warn_unknown_parameters`).

An override the node does not declare is warned about with the closest declared names, and so is a params-file
section that names the node but does not apply to it, one whose name is a near miss of the node's, and a key
repeated for it. ``startup.run_nodes`` calls it for every node it makes.
"""

from __future__ import annotations

import difflib
from typing import Sequence

from rclpy.node import Node

from ..core import config_io
from ..core.config_io import retired_reasons
from ..core.tracking.tracker_config import TrackerConfig
from ..node_parameters import IMPLICIT


def warn_unmatched_sections(node: Node, files: Sequence[str]) -> list[str]:
    """Warn about params-file sections meant for ``node`` that do not apply to it, and keys repeated for it.

    rcl matches a section's key against the fully qualified name, so ``tracker_node:`` is silently dropped for
    ``/cam0/tracker_node`` (:func:`~cnn_fct_tracker.core.config_io.sections_missing_the_node`); a section whose
    node name is a near miss of this node's (``trackr_node``) applies to no node; a key repeated in a section
    that applies to it keeps its last value only. One warning each; returns the section keys warned about.
    """
    fqn, name = node.get_fully_qualified_name(), node.get_name()
    unmatched, log = [], node.get_logger()
    for path in files:
        repeated = []
        try:
            document = config_io.read_params_document(path, allow_repeated=True, repeated=repeated)
            named = config_io.sections_missing_the_node(document, fqn, path)
        except (OSError, ValueError):  # checked before rcl read it (check_params_files): not for this node to say
            continue
        if named:
            unmatched += named
            log.warning(f"{path}: section(s) {', '.join(map(repr, named))} name {name} but none applies to {fqn} "
                        f"(rcl matches keys against the fully qualified name), so their parameters are ignored; "
                        f"write '/**/{name}' for every namespace or '{fqn}' for this one")
        for key, meant in config_io.misspelled_sections(document):
            if meant == name:
                unmatched.append(key)
                log.warning(f"{path}: section {key!r} names no node (did you mean {name}?), so its parameters are "
                            f"ignored; write '/**/{name}'")
        for repeat in repeated:
            if config_io.node_key_matches(repeat.section, fqn):
                log.warning(f"{path}: {repeat.describe()}; only the last value is used")
    return unmatched


def warn_unknown_parameters(node: Node, files: Sequence[str] = ()) -> list[str]:
    """Warn about every parameter override (params file, ``-p``) that ``node`` does not declare; return their names.

    A typo in a params file (``max_agee_seconds: 2``) is otherwise ignored without a word. Each warning names
    the parameter and the declared names closest to it. QoS overrides are skipped: a node declares those
    only for the endpoints it creates, which may depend on its state. The params ``files`` given are also
    checked for sections that name the node but do not apply to it (:func:`warn_unmatched_sections`).
    """
    declared = set(node._parameters)
    unknown = sorted(name for name in node._parameter_overrides if name not in declared
                     and name not in IMPLICIT and not name.startswith("qos_overrides."))
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=3, cutoff=0.6)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        retired = retired_reasons(TrackerConfig, [name])  # an older version's key: say what replaced it
        hint = f"; {retired[0]}" if retired else hint
        node.get_logger().warning(f"parameter {name!r} is set but {node.get_name()} declares no such parameter; "
                                  f"it is ignored{hint}")
    warn_unmatched_sections(node, files)
    return unknown
