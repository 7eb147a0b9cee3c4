# SPDX-License-Identifier: Apache-2.0
"""A node's process: :func:`run` (init, spin, one line and exit 2 when it cannot start) and the start-up checks.

At start every parameter override the node does not declare is warned about with the closest declared names
(:func:`warn_unknown_parameters`), and so is a params-file section that names the node but does not apply to it.
"""

from __future__ import annotations

import difflib
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core import config_io
from ..core.config_io import retired_reasons
from ..core.tracking.tracker_config import TrackerConfig
from ..node_parameters import IMPLICIT
from .lifecycle import ConfigureFailed


def params_files(args: list[str] | None = None) -> list[str]:
    """Return the ``--params-file`` paths among the ROS arguments of ``args`` (``sys.argv`` by default)."""
    args = sys.argv if args is None else args
    files, ros = [], False
    for index, arg in enumerate(args):
        if arg in ("--ros-args", "--"):
            ros = arg == "--ros-args"
        elif ros and arg == "--params-file" and index + 1 < len(args):
            files.append(args[index + 1])
    return files


def warn_unmatched_sections(node: Node, files: Sequence[str]) -> list[str]:
    """Warn about params-file sections meant for ``node`` by name that do not apply to it; return their keys.

    rcl matches a section's key against the fully qualified name, so ``tracker_node:`` is silently
    dropped for ``/cam0/tracker_node``: see :func:`~cnn_fct_tracker.core.config_io.sections_missing_the_node`.
    """
    fqn, name = node.get_fully_qualified_name(), node.get_name()
    unmatched = []
    for path in files:
        try:
            named = config_io.sections_missing_the_node(config_io.read_params_document(path), fqn, path)
        except (OSError, ValueError):  # rcl read it at init; what it could not read is its error to report
            continue
        if named:
            unmatched += named
            node.get_logger().warning(
                f"{path}: section(s) {', '.join(map(repr, named))} name {name} but none applies to {fqn} "
                f"(rcl matches keys against the fully qualified name), so their parameters are ignored; "
                f"write '/**/{name}' for every namespace or '{fqn}' for this one")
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


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Run a node the ros2/examples way: init, spin, always destroy the node and shut down.

    A node that cannot start (a parameter out of bounds, of the wrong type, a required one missing, a
    configure that fails with ``exit_on_configure_failure``) logs one error line and the process exits
    with code 2, without a traceback.
    """
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    rclpy.init(args=args)
    node, code = None, 0
    try:
        node = node_factory()
        warn_unknown_parameters(node, params_files(args))
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        # SIGINT shuts the context down between two waits of the executor: rclpy then fails to make the next wait
        # set ("the given context is not valid"). That is a normal stop, not a failure (exit 0); anything else is.
        if rclpy.ok():
            raise
    except (ValueError, ParameterException, ConfigureFailed) as error:
        module = sys.modules.get(getattr(node_factory, "__module__", ""))  # under ``python -m``: __main__
        spec = getattr(module, "__spec__", None)
        name = (spec.name if spec is not None else getattr(node_factory, "__module__", "node")).rsplit(".", 1)[-1]
        rclpy.logging.get_logger(name).fatal(f"cannot start: {error}")
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)
