# SPDX-License-Identifier: Apache-2.0
"""pipeline_process: segmentation_node, detection_node and tracker_node in one process, handing over in memory.

The same node classes with the same names, parameters, topics and lifecycle as the separate executables (every
params file applies unchanged; each lifecycle node configures and activates itself, ``autostart``), made while an
``in_process.Handoff`` is active: the camera image is received once and given to every stage that reads it, the
regions and the detections go to the next stage as the very message objects they publish — nothing is serialised
between the stages — and every topic is still published for observers. segmentation_node runs only when
detection_node's backend (its ``-p``, else the params files', else the default) is ``regions``, as ``cnn-fct
graph`` starts it; ``public`` relays the recorded ``detections_in``, a model backend detects on the image.

Each node is spun by an executor on a thread of its own, as in a process of its own; the tracker's inputs from
the other stages are handed to it on one more thread (``latest_only.InOrder``, in order), so that the detection of
the next frame overlaps the tracking of this one (onnxruntime releases the GIL while it runs a network; the
Python parts share it). ``drop_when_busy`` is honoured as in separate processes; then detection_node holds its
next frame while the tracker is busy when overlapping the two is measured to slow it down (``OverlapGate``).

A node's own value: ``-p detection_node:backend:=onnx`` (rcl reads a node-name prefix only in the root
namespace, so those are handed to the node as its own arguments). A node that cannot start (e.g. a model that
does not load, with ``exit_on_configure_failure``) is one line and exit 2, as for the separate executables.
"""

from __future__ import annotations

import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from ..core import config_io
from ..core.detection.detectors import DetectorConfig
from . import in_process
from .arguments import params_files
from .latest_only import InOrder, one_frame_in_flight
from .startup import make_node, run_nodes

#: The nodes of the process, in the order they are made (a stage's publisher exists before its consumer subscribes).
NODE_NAMES = ("segmentation_node", "detection_node", "tracker_node")


def split_arguments(args: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Return the process's ROS arguments without the ``-p NODE:NAME:=VALUE`` of our nodes, and those per node.

    A node's list is ``["--ros-args", "-p", "NAME:=VALUE", ...]`` (empty when it has none).
    """
    common, own, ros, skip = [], {name: [] for name in NODE_NAMES}, False, False
    for index, arg in enumerate(args):
        if skip:
            skip = False
            continue
        if arg in ("--ros-args", "--"):
            ros = arg == "--ros-args"
        elif ros and arg in ("-p", "--param") and index + 1 < len(args):
            node, sep, rule = args[index + 1].partition(":")
            if sep and node in own and ":=" in rule:
                own[node] += ["-p", rule]
                skip = True
                continue
        common.append(arg)
    return common, {name: (["--ros-args", *values] if values else []) for name, values in own.items()}


def planned_backend(args: list[str], own: list[str]) -> str:
    """Return the ``backend`` detection_node will read: its own ``-p``, else a global one, else the params files'."""
    def values(arguments: list[str]) -> list[str]:
        return [rule.split(":=", 1)[1].strip("'\"") for flag, rule in zip(arguments, arguments[1:])
                if flag in ("-p", "--param") and rule.startswith("backend:=")]
    given = values(own) or values(args)
    if given:
        return given[-1]
    namespace = next((rule.split(":=", 1)[1] for flag, rule in zip(args, args[1:])
                      if flag in ("-r", "--remap") and rule.startswith("__ns:=")), "")
    for path in reversed(params_files(args)):  # the last file wins
        try:
            value = config_io.load_yaml_parameters(path, "detection_node", namespace).get("backend")
        except (OSError, ValueError):  # the node reads the file itself and says what is wrong with it
            value = None
        if value is not None:
            return str(value)
    return DetectorConfig().backend


def build(common: list[str], own: dict[str, list[str]], handoff: in_process.Handoff, made: list) -> InOrder:
    """Make the nodes into ``made`` (the tracker's deliveries routed to the returned worker)."""
    from .detection_node import DetectionNode
    from .segmentation_node import SegmentationNode
    from .tracker_node import TrackerNode

    worker = InOrder(lambda item: item[0](item[1]),
                     lambda error: rclpy.logging.get_logger("tracker_node").error(f"tracking worker: {error}"))
    handoff.route("tracker_node", worker.put)
    classes = {"segmentation_node": SegmentationNode, "detection_node": DetectionNode, "tracker_node": TrackerNode}
    segmenting = planned_backend(common, own["detection_node"]) == "regions"
    for name in NODE_NAMES:
        if name != "segmentation_node" or segmenting:
            made.append(make_node(classes[name], cli_args=own[name] or None))
    if made[-2].latest is not None:  # live: hold the next frame while tracking, where that is measured to pay
        one_frame_in_flight(made[-2].latest, [worker, made[-1].latest])
    return worker


def spin_each(nodes: list) -> None:
    """Spin every node with an executor of its own, the first on this thread; a node's failure ends all of them.

    Each executor is shut down only once its thread has ended (rclpy's ``shutdown`` destroys the guard condition
    a spinning thread waits on): the threads end with the context, which SIGINT shuts down, and so does a failure.
    """
    executors, errors = [SingleThreadedExecutor() for _ in nodes], []
    for executor, node in zip(executors, nodes):
        executor.add_node(node)

    def spin(executor: SingleThreadedExecutor) -> None:
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except BaseException as error:  # what would end the node's own process ends this one (re-raised below)
            if rclpy.ok():  # not the "context is not valid" of a SIGINT between two waits
                errors.append(error)
            rclpy.try_shutdown()
    threads = [threading.Thread(target=spin, args=(executor,), daemon=True) for executor in executors[1:]]
    for thread in threads:
        thread.start()
    spin(executors[0])
    rclpy.try_shutdown()  # the main spin ended (SIGINT, a failure): so do the others
    for thread in threads:
        thread.join(10.0)
    for executor in executors:
        executor.shutdown(timeout_sec=0)
    if errors:
        raise errors[0]


def main(args: list[str] | None = None) -> None:
    common, own = split_arguments(list(sys.argv if args is None else args))
    handoff = in_process.activate()
    workers: list[InOrder] = []
    try:
        run_nodes(lambda made: workers.append(build(common, own, handoff, made)), common, "pipeline_process",
                  spin=spin_each, before_destroy=lambda: [worker.close() for worker in workers])
    finally:
        in_process.deactivate()


if __name__ == "__main__":
    main()
