# SPDX-License-Identifier: Apache-2.0
"""A node's process: :func:`run` (init, spin, one line and exit 2 when it cannot start) and the start-up checks.

Before rcl reads them, the params files and QoS overrides are checked (:func:`check_params_files`): what would end
in an rcl traceback is one line and exit 2. At start every parameter override the node does not declare is warned
about with the closest declared names (:func:`warn_unknown_parameters`), and so is a params-file section that names
the node but does not apply to it, one whose name is a near miss of the node's, and a key repeated for it.
"""

from __future__ import annotations

import difflib
import os
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core import config_io
from ..core.config_io import retired_reasons
from ..core.tracking.tracker_config import TrackerConfig
from ..dds import use_large_data_profile
from ..node_parameters import IMPLICIT
from .arguments import check_params_files, params_files
from .lifecycle import ConfigureFailed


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


def _process_name(node_factory: Callable[[], Node]) -> str:
    module = sys.modules.get(getattr(node_factory, "__module__", ""))  # under ``python -m``: __main__
    spec = getattr(module, "__spec__", None)
    return (spec.name if spec is not None else getattr(node_factory, "__module__", "node")).rsplit(".", 1)[-1]


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Run a node the ros2/examples way: init, spin, always destroy the node and shut down.

    A node that cannot start (a parameter out of bounds, of the wrong type, a required one missing, a
    configure that fails with ``exit_on_configure_failure``, a params file that is not YAML or sets a QoS
    override out of range: :func:`check_params_files`) logs one error line and the process exits with code 2,
    without a traceback.
    """
    run_nodes(lambda made: made.append(make_node(node_factory)), args, _process_name(node_factory))


def make_node(node_type: type, **kwargs) -> Node:
    """Return ``node_type(**kwargs)``; when the constructor raises, the rcl node it already made is destroyed first.

    A node whose constructor failed after ``Node.__init__`` (a parameter refused, a configure that failed) is no
    one's to destroy: left to the interpreter's exit, after ``rclpy.shutdown``, it sometimes hung the process
    (with other participants on the domain) after its one "cannot start" line.
    """
    node = node_type.__new__(node_type)
    try:
        node.__init__(**kwargs)
    except BaseException:
        _destroy_partly_made(node)
        raise
    return node


def _destroy_partly_made(node: Node) -> None:
    try:  # the node's own clean-up first (threads it started); it may need what the constructor did not make
        type(node).destroy_node(node)
    except Exception:  # noqa: BLE001 - the constructor's error is the one reported
        try:
            Node.destroy_node(node)
        except Exception:  # noqa: BLE001 - the rcl node was never made, or is gone already
            pass


def run_nodes(build: Callable[[list], None], args: list[str] | None, name: str,
              spin: Callable[[list], None] | None = None, before_destroy: Callable[[], None] | None = None) -> None:
    """Run the nodes ``build(made)`` appends to ``made`` in one process, as :func:`run` runs one.

    ``spin(made)`` spins them (default: ``rclpy.spin`` of the one node); ``before_destroy()`` runs before they are
    destroyed. Each one made is destroyed at the end, also when a later one could not start (exit 2, one line).
    """
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    try:
        check_params_files(args)
        use_large_data_profile()  # images through shared memory (dds.LARGE_DATA_PROFILE), unless the user chose
        rclpy.init(args=args)
    except (OSError, ValueError, _rclpy.RCLError) as error:  # RCLError: what rcl still refuses in the arguments
        rclpy.logging.get_logger(name).fatal(f"cannot start: {' '.join(str(error).split())}")
        sys.exit(2)
    made: list = []
    code = 0
    try:
        build(made)
        for node in made:
            warn_unknown_parameters(node, params_files(args))
        (spin or (lambda nodes: rclpy.spin(nodes[0])))(made)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        # SIGINT shuts the context down between two waits of the executor: rclpy then fails to make the next wait
        # set ("the given context is not valid"). That is a normal stop, not a failure (exit 0); anything else is.
        if rclpy.ok():
            raise
    except (ValueError, ParameterException, ConfigureFailed) as error:
        rclpy.logging.get_logger(name).fatal(f"cannot start: {error}")
        code = 2
    finally:
        if before_destroy is not None:
            before_destroy()
        for node in reversed(made):
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        # A process that never ran has nothing left to finalise, and the interpreter's exit once hung one past its
        # "cannot start" line (one thread spinning, no Python frame left: py-spy), so it ends here.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
