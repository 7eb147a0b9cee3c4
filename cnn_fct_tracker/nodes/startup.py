# SPDX-License-Identifier: Apache-2.0
"""A node's process: :func:`run` (init, spin, one line and exit 2 when it cannot start) and the start-up checks.

Before rcl reads them, the params files and QoS overrides are checked (:func:`check_params_files`): what would end
in an rcl traceback is one line and exit 2. At start, what is set for a node but not used by it is warned about
(:mod:`.unknown_parameters`).
"""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..dds import use_large_data_profile
from .arguments import check_params_files, params_files
from .lifecycle import ConfigureFailed
from .process_end import bounded_teardown, end_process, ignore_stop_signals
from .unknown_parameters import warn_unknown_parameters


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
    one's to destroy: it was left to the interpreter's exit, after ``rclpy.shutdown``, and such a process once
    hung past its one "cannot start" line (in CI; here 1 of about 440 starts beside other nodes on the domain).
    """
    node = node_type.__new__(node_type)
    try:
        node.__init__(**kwargs)
    except BaseException as error:  # a SIGINT while it was being made too: its destroy_node may hang as well
        code = _exit_code(error)
        with bounded_teardown(_process_name(node_type), code, str(error) if code == 2 else ""):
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
    Then the process ends (code 0, or 2), with the output flushed but without the interpreter's finalisation, and
    at most :data:`.process_end.TEARDOWN_SECONDS` after it stopped: an unexpected error is raised as it is.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    try:
        check_params_files(args)
        use_large_data_profile()  # images through shared memory (dds.LARGE_DATA_PROFILE), unless the user chose
        rclpy.init(args=args)
    except _rclpy.UnknownROSArgsError as error:  # after --ros-args: a flag rcl does not know
        rclpy.logging.get_logger(name).fatal(f"cannot start: unknown ROS arguments {error} (after --ros-args: "
                                             "-p NAME:=VALUE, --params-file FILE, -r FROM:=TO, --log-level LEVEL)")
        sys.exit(2)
    except (OSError, ValueError, _rclpy.RCLError) as error:  # RCLError: what rcl still refuses in the arguments
        rclpy.logging.get_logger(name).fatal(f"cannot start: {' '.join(str(error).split())}")
        sys.exit(2)
    made: list = []
    code = 0
    try:
        try:
            build(made)
            for node in made:
                warn_unknown_parameters(node, params_files(args))
            (spin or (lambda nodes: rclpy.spin(nodes[0])))(made)
        except BaseException as error:
            if _exit_code(error) == 1:  # not a stop, not a node that cannot start: raised as it is
                raise
            code = _exit_code(error)
            if code == 2:  # one line: a YAML error's own line breaks are joined
                rclpy.logging.get_logger(name).fatal(f"cannot start: {' '.join(str(error).split())}")
    except KeyboardInterrupt:
        # A SIGINT's KeyboardInterrupt comes when the main thread next checks for signals, which may be after the
        # stop it asked for was seen (CI: in rclpy's Executor.__init__, the constructor done): a stop all the same.
        pass
    finally:
        ignore_stop_signals()  # a late or second SIGINT must not cut the teardown short: results are written there
        with bounded_teardown(name, code):
            if before_destroy is not None:
                before_destroy()
            for node in reversed(made):
                node.destroy_node()
            rclpy.try_shutdown()
    end_process(code)  # nodes destroyed, rclpy shut down: nothing left for the interpreter to finalise


def _exit_code(error: BaseException) -> int:
    """Return the exit code of a process that ``error`` stopped: 0 a stop, 2 a node that cannot start, 1 otherwise."""
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    if isinstance(error, (KeyboardInterrupt, ExternalShutdownException)):
        return 0
    if isinstance(error, _rclpy.RCLError):
        # SIGINT shuts the context down between two waits of the executor: rclpy then fails to make the next wait
        # set ("the given context is not valid"). A normal stop, not a failure; with the context up it is one.
        return 1 if rclpy.ok() else 0
    return 2 if isinstance(error, (ValueError, ParameterException, ConfigureFailed)) else 1
