# SPDX-License-Identifier: Apache-2.0
"""Parameters read only at start are read-only; the config-dataclass ones stay dynamic and really reconfigure.

Over the parameter services, as ``ros2 param set`` calls them (a client node, the ``SetParameters``
service), and for every parameter each node declares.
"""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from cnn_fct_tracker.core import config_io  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig  # noqa: E402
from cnn_fct_tracker.core.runtime.health import DiagnosticsConfig  # noqa: E402
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig  # noqa: E402
from cnn_fct_tracker.node_parameters import IMPLICIT  # noqa: E402
from cnn_fct_tracker.nodes.detection_node import DetectionNode  # noqa: E402
from cnn_fct_tracker.nodes.parameters import ConfigParameters  # noqa: E402
from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode  # noqa: E402
from cnn_fct_tracker.nodes.tracker_node import TrackerNode  # noqa: E402


def set_over_service(context, node, parameters: list[Parameter], timeout: float = 20.0):
    """Call ``<node>/set_parameters`` from another node, as ``ros2 param set`` does; return the results."""
    client_node = rclpy.create_node("param_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    try:
        client = client_node.create_client(SetParameters, f"{node.get_fully_qualified_name()}/set_parameters")
        deadline = time.monotonic() + timeout
        while not client.service_is_ready() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        future = client.call_async(SetParameters.Request(parameters=[p.to_parameter_msg() for p in parameters]))
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), "set_parameters did not answer"
        return future.result().results
    finally:
        executor.remove_node(node)
        executor.shutdown()
        client_node.destroy_node()


def test_set_parameters_on_a_start_only_parameter_is_refused_and_on_a_tracker_config_field_reconfigures(context):
    node = TrackerNode(context=context)  # use_image true: image_reliability and image_depth are declared too
    try:
        assert node.tracker.config.max_age_seconds == 2.4 and node.tracker.max_age_frames == 72  # 25 FPS
        refused = set_over_service(context, node, [Parameter("use_image", value=False),
                                                   Parameter("image_reliability", value="reliable"),
                                                   Parameter("max_detections", value=5)])
        for result, name in zip(refused, ("use_image", "image_reliability", "max_detections")):
            assert not result.successful and "read-only" in result.reason and name in result.reason, result
        assert node.get_parameter("use_image").value is True and node.p["max_detections"] == 500
        assert node.get_parameter("image_reliability").value == "best_effort"
        accepted = set_over_service(context, node, [Parameter("max_age_seconds", value=3.0)])
        assert accepted[0].successful, accepted
        assert node.tracker.config.max_age_seconds == 3.0 and node.tracker.max_age_frames == 90
    finally:
        node.destroy_node()


def config_parameter_names(node) -> set[str]:
    """Names the node's :class:`~cnn_fct_tracker.nodes.parameters.ConfigParameters` validate and apply on a set."""
    owners = [getattr(callback, "__self__", None) for callback in node._on_set_parameters_callbacks]
    return {o.prefix + name for o in owners if isinstance(o, ConfigParameters) for name in o.names}


NODES = [
    (TrackerNode, [], [("", TrackerConfig), ("diagnostics.", DiagnosticsConfig)]),
    (DetectionNode, [Parameter("backend", value="public")],
     [("", DetectorConfig), ("segmentation.", SegmentationConfig), ("diagnostics.", DiagnosticsConfig)]),
    (SegmentationNode, [], [("", SegmentationConfig), ("diagnostics.", DiagnosticsConfig)]),
]


@pytest.mark.parametrize("node_type, overrides, configs", NODES, ids=lambda v: getattr(v, "__name__", ""))
def test_every_parameter_but_the_config_fields_is_read_only(context, node_type, overrides, configs):
    node = node_type(context=context, parameter_overrides=overrides)
    try:
        dynamic = config_parameter_names(node)
        assert {prefix + name for prefix, config in configs for name in config_io.flatten(config())} <= dynamic
        names = set(node._parameters) - IMPLICIT
        writable = {name for name in names if not node.describe_parameter(name).read_only}
        assert writable == dynamic, (writable - dynamic, dynamic - writable)
        start_only = names - dynamic
        assert {"max_image_pixels", "image_reliability", "image_depth"} <= start_only
        assert all("[read at start]" in node.describe_parameter(n).description for n in start_only
                   if not n.startswith("qos_overrides.")), start_only  # rclpy's own are read-only already
    finally:
        node.destroy_node()
