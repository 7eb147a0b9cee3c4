# SPDX-License-Identifier: Apache-2.0
"""What every node shares: parameters generated from config dataclasses, QoS, reports, autostart, main()."""

from __future__ import annotations

import difflib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions

from ..core import config_io
from ..core.data.mot import atomic_write_text
from ..core.runtime.frame_stats import SequenceGaps
from ..core.runtime.health import DiagnosticsConfig, HealthMonitor, Level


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


def declare_spec(node: Node, spec) -> Any:
    """Declare one :class:`cnn_fct_tracker.node_parameters.ParameterSpec` (see :func:`declare`); return its value."""
    return declare(node, spec.name, spec.default, spec.description, spec.minimum, spec.maximum, spec.choices)


def max_image_pixels(node: Node) -> int:
    """Declare ``max_image_pixels``: an image with more is refused before its pixels are copied (bounded memory)."""
    from ..ros_conversions import DEFAULT_MAX_PIXELS

    return declare(node, "max_image_pixels", DEFAULT_MAX_PIXELS, "images with more pixels are refused (bounded memory)",
                   1, 1 << 30)


def output_qos() -> QoSProfile:
    """Return the QoS of outputs: reliable with a little history, so a slow subscriber still sees every frame.

    A new profile per call: rclpy's QoS overrides write into the profile they are given, so a shared
    one would carry one topic's overrides to the next.
    """
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

#: The frame links (regions, detections, tracks) accept ``qos_overrides.<topic>.<publisher|subscription>.*``
#: parameters, the ROS 2 way to change QoS at start-up; ``cnn-fct graph`` makes them transient-local so
#: that a node matching its peer a moment late still gets the first frames.
LINK_OVERRIDES = QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                                    QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY))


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


def link_publisher(node, msg_type: type, topic: str, lifecycle: bool = False):
    """Create a publisher of a frame link (reliable :func:`output_qos`, :data:`LINK_OVERRIDES`, QoS events logged).

    With ``lifecycle``, a lifecycle publisher of ``node`` (an ``rclpy.lifecycle.LifecycleNode``): silent until active.
    """
    create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
    return create(msg_type, topic, output_qos(), qos_overriding_options=LINK_OVERRIDES,
                  event_callbacks=publisher_events(node, topic))


def link_subscription(node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                      counters: dict | None = None):
    """Create a subscription to a frame link (reliable, overridable like :func:`link_publisher`; QoS events counted).

    With ``counters``, messages that never reached the callback (a burst beyond the history depth, lost
    in transport) are counted in ``counters["lost_messages"]``, from gaps in the publisher's sequence numbers
    (a link has one publisher; a restarted one starts a new count, see ``core.frame_stats.SequenceGaps``).
    """
    if counters is None:
        receive = callback
    else:
        counters.setdefault("lost_messages", 0)
        gaps = SequenceGaps()

        def receive(msg, info) -> None:
            lost = gaps.add(info.get("publication_sequence_number"))
            if lost:
                counters["lost_messages"] += lost
                node.get_logger().warning(f"{lost} message(s) on '{topic}' lost before they reached the node "
                                          f"({counters['lost_messages']} so far)", throttle_duration_sec=5.0)
            callback(msg)
    return node.create_subscription(msg_type, topic, receive, output_qos(), qos_overriding_options=LINK_OVERRIDES,
                                    event_callbacks=subscription_events(node, topic, counters))


def image_qos(node: Node) -> QoSProfile:
    """Sensor-data QoS for image inputs, with ``image_reliability`` and ``image_depth`` parameters."""
    reliability = declare(node, "image_reliability", "best_effort", "QoS reliability of image subscriptions",
                          choices=("best_effort", "reliable"))
    depth = declare(node, "image_depth", 1, "QoS depth of image subscriptions (1 keeps the newest)", 1, 10_000)
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort"
                      else ReliabilityPolicy.RELIABLE, durability=qos_profile_sensor_data.durability)


def subscription_events(node: Node, topic: str, counters: dict | None = None) -> SubscriptionEventCallbacks:
    """QoS event callbacks that name the topic and the mismatch (the usual silent 'nothing arrives').

    With ``counters``, ``counters["incompatible_qos"]`` counts the events (for diagnostics).
    """
    def incompatible(event) -> None:
        if counters is not None:
            counters["incompatible_qos"] = counters.get("incompatible_qos", 0) + 1
        node.get_logger().warning(
            f"incompatible QoS on subscription '{topic}': last policy {event.last_policy_kind.name}, "
            f"{event.total_count} publisher(s) cannot connect")
    return SubscriptionEventCallbacks(incompatible_qos=incompatible)


def publisher_events(node: Node, topic: str) -> PublisherEventCallbacks:
    """Publisher-side counterpart of :func:`subscription_events`."""
    def incompatible(event) -> None:
        node.get_logger().warning(
            f"incompatible QoS on publisher '{topic}': last policy {event.last_policy_kind.name}, "
            f"{event.total_count} subscriber(s) cannot connect")
    return PublisherEventCallbacks(incompatible_qos=incompatible)


def diagnostics_monitor(node: Node) -> HealthMonitor:
    """Return the :class:`~cnn_fct_tracker.core.runtime.health.HealthMonitor` of ``node``, made on first use.

    The first call declares its thresholds, the fields of ``DiagnosticsConfig`` as ``diagnostics.*``
    parameters (validated, and changeable at run time: a change applies from the next status on).
    :func:`autostart` makes it for a node that publishes ``/diagnostics``, so that the parameters exist
    from the start (a params file's values are then checked, and not warned about as unknown).
    """
    monitor = getattr(node, "_diagnostics_monitor", None)
    if monitor is None:
        monitor = HealthMonitor()
        monitor.reconfigure(ConfigParameters(node, DiagnosticsConfig, "diagnostics.", monitor.reconfigure).config)
        # Kept on the node: the nodes pass only themselves to counters_status, once per period.
        node._diagnostics_monitor = monitor
    return monitor


def counters_status(node: Node, counters: dict[str, Any], message: str = "running"):
    """Build a ``DiagnosticArray`` with one status named after ``node`` carrying ``counters`` as key/values.

    Its level is judged by the node's :func:`diagnostics_monitor` from how the counters grew over the
    last ``diagnostics.window_seconds`` (dropped, undecodable and stale fractions, latency p95), so it
    goes back to OK when the node recovers; the message then says what crossed which threshold
    (``"tracking: dropped 12% of frames in the last 5 s > 5%"``). The fractions judged are added to
    the key/values as ``window_<name>_fraction``.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    judgement = diagnostics_monitor(node).judge(counters)
    values = {**counters, **{f"window_{name}_fraction": round(v, 4) for name, v in judgement.fractions.items()}}
    text = message if judgement.level is Level.OK else f"{message}: {'; '.join(judgement.problems)}"
    status = DiagnosticStatus(level=bytes([int(judgement.level)]), name=node.get_fully_qualified_name(),
                              message=text, hardware_id="cnn_fct_tracker",
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


def count_sanitized(counters: dict[str, int], report) -> None:
    """Add a :class:`~cnn_fct_tracker.core.detections.SanitizeReport` to a node's counters."""
    counters["invalid_detections"] += report.invalid
    counters["detections_over_limit"] += report.over_limit
    counters["scores_clipped"] += report.score_clipped


def read_detections(node: Node, msg, class_ids: dict[str, int] | None = None):
    """Read the :class:`~cnn_fct_tracker.core.detections.Detections` of ``msg``; none (logged) if unreadable."""
    from .. import ros_conversions as conv
    from ..core.detections import Detections

    try:
        return conv.msg_to_detections(msg) if class_ids is None else conv.msg_to_detections(msg, class_ids)
    except (ValueError, TypeError) as error:
        node.get_logger().warning(f"detections message unusable, taken as none: {error}", throttle_duration_sec=5.0)
        return Detections.empty()


def log_dropped(node: Node, report, stamp_ns: int) -> None:
    """Log (throttled) what :func:`~cnn_fct_tracker.core.detections.sanitize` dropped from one frame, if anything."""
    if report.dropped:
        node.get_logger().warning(f"{report.dropped} detection(s) dropped at stamp {stamp_ns}: {report}",
                                  throttle_duration_sec=5.0)


class ImageDecoder:
    """Image messages to BGR arrays for a node, counting and logging (throttled) what cannot be decoded."""

    def __init__(self, node: Node, max_pixels: int, counters: dict[str, int] | None = None) -> None:
        """With ``counters``, ``counters["undecodable_images"]`` counts the failures too (for diagnostics)."""
        self.node = node
        self.max_pixels = max_pixels
        self.counters = counters
        self.frames_in = 0
        self.undecodable = 0

    def __call__(self, msg):
        """Decode ``msg`` to (H, W, 3) uint8 BGR pixels, or None (counted and logged) when it cannot be."""
        from .. import ros_conversions as conv

        self.frames_in += 1
        try:
            return conv.image_to_bgr(msg, self.max_pixels)
        except conv.ConversionError as error:
            self._failed(error)
            return None

    def size(self, msg) -> tuple[int, int] | None:
        """Return ``(width, height)`` of an image that will decode, or None (counted and logged) if it will not.

        Checks every field :func:`~cnn_fct_tracker.ros_conversions.image_to_numpy` checks, without copying
        the pixels: a header that lies about the size is an undecodable image, never a new resolution.
        """
        from .. import ros_conversions as conv

        self.frames_in += 1
        height, width, step = int(msg.height), int(msg.width), int(msg.step)
        if msg.encoding not in conv.ENCODINGS:
            return self._failed(f"unsupported encoding {msg.encoding!r}")
        dtype, channels = conv.ENCODINGS[msg.encoding]
        if height <= 0 or width <= 0 or height * width > self.max_pixels:
            return self._failed(f"image of {width}x{height} (zero, or more than {self.max_pixels} pixels)")
        if step < width * channels * dtype.itemsize or len(msg.data) != height * step:
            return self._failed(f"step {step} and {len(msg.data)} bytes do not fit {width}x{height} {msg.encoding}")
        return width, height

    def _failed(self, error) -> None:
        self.undecodable += 1
        if self.counters is not None:
            self.counters["undecodable_images"] = self.counters.get("undecodable_images", 0) + 1
        self.node.get_logger().warning(f"undecodable image ({self.undecodable} so far): {error}",
                                       throttle_duration_sec=5.0)


class JsonReport:
    """A node's ``report_path`` JSON: its counters and, per frame it logs, ``[stamp_ns, wall_ns, processing_ms]``.

    Rewritten atomically from timers and at shutdown, so a failed write (unwritable path) is logged
    once and never raised: a report must not stop the node (nor its spin).

    Parameters
    ----------
    node : rclpy Node
        For the log line.
    path : str or Path
        Empty: no report (every method does nothing).
    counters : dict or callable () -> dict
        The counters to write (read at each write).
    """

    def __init__(self, node: Node, path: str | Path, counters: dict[str, int] | Callable[[], dict]) -> None:
        self.node = node
        self.path = str(path)
        self._counters = counters if callable(counters) else (lambda: counters)
        self.frames: list[tuple[int, int, float]] = []
        self._written_frames = 0
        self.failed = False

    def __bool__(self) -> bool:
        return bool(self.path)

    def frame(self, stamp_ns: int, processing_ms: float) -> None:
        """Log one answered frame with the wall-clock time now (kept in memory until written)."""
        if self.path:
            self.frames.append((int(stamp_ns), time.time_ns(), float(processing_ms)))

    def write(self, only_if_new_frames: bool = False) -> bool:
        """Write the report; returns whether it was written (False without a path or on failure)."""
        if not self.path or (only_if_new_frames and len(self.frames) == self._written_frames):
            return False
        self._written_frames = len(self.frames)  # a failed write is retried only when frames arrive
        data = {"counters": dict(self._counters()), "frames": [list(f) for f in self.frames]}
        try:
            atomic_write_text(self.path, json.dumps(data))
        except OSError as error:  # unwritable folder, full disk: the node keeps running
            if not self.failed:
                self.node.get_logger().error(f"cannot write report_path {self.path}: {error} "
                                             "(further failures are not logged; the node keeps running)")
            self.failed = True
            return False
        return True


class ConfigureFailed(RuntimeError):
    """A lifecycle node told to exit when it cannot configure (``exit_on_configure_failure``) could not."""


def autostart(node) -> None:
    """Declare ``autostart`` (default true) on a lifecycle node and, if set, configure and activate it now.

    A failed configure leaves the node unconfigured (its ``on_configure`` logs why), so ``ros2 run`` just
    works when all is well and a broken model shows up as one clear log line instead of a crash loop.
    With ``exit_on_configure_failure`` (what ``cnn-fct graph`` sets) the process exits with code 2 instead,
    so that a graph that cannot track fails at once rather than answering nothing.
    """
    from rclpy.lifecycle import TransitionCallbackReturn

    if any(publisher.topic_name == "/diagnostics" for publisher in node.publishers):
        diagnostics_monitor(node)  # its thresholds are parameters from the start, checked before configure
    exit_on_failure = declare(node, "exit_on_configure_failure", False,
                              "exit (code 2) when the autostart configure fails, instead of waiting unconfigured")
    if declare(node, "autostart", True, "configure and activate at start"):
        if node.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            node.trigger_activate()
        elif exit_on_failure:
            raise ConfigureFailed(f"{node.get_name()} did not configure (the reason is logged above)")


#: Parameters every node has without declaring them itself.
IMPLICIT_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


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
                     and name not in IMPLICIT_PARAMETERS and not name.startswith("qos_overrides."))
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=3, cutoff=0.6)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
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
