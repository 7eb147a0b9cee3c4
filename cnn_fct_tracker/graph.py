# SPDX-License-Identifier: Apache-2.0
"""Run the node graph on a bag as processes (what launch/pipeline.launch.py does, for installs without ros2launch).

The processes are :mod:`.graph_processes`' (player, segmentation, detection, tracker, recorder); a run succeeds,
and writes its result, only when every frame of the bag was answered (a live run: answered, or dropped while busy
and counted by the node that dropped it; the result then has no rows for those frames).

Several cameras: one such pipeline per ROS namespace (``/cam0``, ``/cam1``, ...; every remap is relative,
so the pipelines never see each other's topics). Where the processes run is a :class:`Deployment`: this machine
by default; the lab (``tools/cnn_fct_lab``) has one that runs them in network namespaces as separate hosts.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import shutil
import stat
import struct
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .core.output_paths import write_destination
from .dds import (  # noqa: F401 (re-exported: what graph runs need)
    DOMAINS,
    LOCALHOST_PEERS,
    MAX_DOMAIN_ID,
    loopback_peers_profile,
    many_process_environment,
    reserve_domain,
    ros_environment,
)
from .graph_processes import (  # noqa: F401 (re-exported)
    NODES,
    WAIT_FOR,
    Deployment,
    Graph,
    GraphConfig,
    GraphError,
    Placement,
    detection_backend,
    graph_commands,
    image_input,
)
from .run_outputs import (  # noqa: F401
    check_output_dir,
    claim_output_dir,
    latency_summary,
    remove_earlier_output,
    umask,
)

LOGGER = logging.getLogger(__name__)

@dataclass(frozen=True)
class GraphRun:
    """A graph run that accounted for every frame of its bag: answered, or (live) dropped while busy and counted.

    Attributes
    ----------
    output_path : the result file, written (renamed into place) only now
    frames : frames of the bag; every one answered, except those ``dropped`` counts
    seconds : wall time of the run
    exit_codes : of every process (all 0)
    link_bytes : on a run with a :class:`Deployment`, what its ``traffic()`` returned (e.g. bytes per host link,
        the same for every camera of the run); empty on this machine
    dropped : a live run's frames dropped while busy, by node (``frames_dropped_busy``); empty otherwise
    """

    output_path: Path
    frames: int
    seconds: float
    exit_codes: dict[str, int]
    link_bytes: dict = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def answered(self) -> int:
        """Return the frames answered: all of them but the dropped ones."""
        return self.frames - sum(self.dropped.values())


def header_stamp_ns(cdr: bytes) -> int:
    """Return the header stamp of a serialised message whose first field is a ``std_msgs/Header`` (raw CDR)."""
    order = "<" if cdr[1] & 1 else ">"  # the encapsulation kind: CDR_LE is 0x0001, CDR_BE 0x0000
    seconds, nanoseconds = struct.unpack_from(f"{order}iI", cdr, 4)
    return seconds * 1_000_000_000 + nanoseconds


def bag_frame_stamps(bag: Path, topic: str) -> list[int]:
    """Return the distinct header stamps of ``topic`` in ``bag``, in order: the frames a graph run must answer."""
    from .bags import read_bag

    return sorted({header_stamp_ns(message.data) for message in read_bag(bag, [topic])})


def check_destination(path: Path) -> None:
    """Refuse an output path that cannot be written: a folder, a parent that is missing, not a folder or read-only."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise GraphError(f"--out {path} is a folder; give a file name")
    if not parent.is_dir():
        raise GraphError(f"--out {path}: its folder {parent} does not exist or is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise GraphError(f"--out {path}: its folder {parent} is not writable")


#: The nodes that write a ``report_path`` of the user's (the recorder's is the run's own).
REPORTING_NODES = ("detection_node", "tracker_node")


def report_paths(config: GraphConfig) -> dict[str, Path]:
    """Return ``{node: report_path}`` of the nodes given one (their node parameter, else the params file's)."""
    from .core import config_io

    paths = {}
    for name in REPORTING_NODES:
        value = config.node_parameters.get(name, {}).get("report_path")
        if value is None and config.params_file is not None:
            try:
                value = config_io.load_yaml_parameters(config.params_file, name, config.namespace).get("report_path")
            except ValueError:  # no section applies to the node here: it warns, and writes no report
                value = None
        if value:
            paths[name] = Path(str(value))
    return paths


def check_report_path(name: str, path: Path) -> None:
    """Refuse a node's ``report_path`` it could not write: a folder, or under something that is not a writable folder.

    The node makes missing folders; the first folder of the path that exists must be writable.
    """
    if path.is_dir():
        raise GraphError(f"{name} report_path {path} is a folder; give a file name")
    folder = path.parent if str(path.parent) else Path(".")
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise GraphError(f"{name} report_path {path}: {folder} is not a writable folder, so {name} could not "
                         "write its report")


def _last_error(log: Path) -> str:
    """Return the last error line of a node's log ('' if none)."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    # The first error is the cause (a configure that failed); what follows it is the consequence.
    errors = [line.strip() for line in lines if "[ERROR]" in line] or \
        [line.strip() for line in lines if "[FATAL]" in line or "Error" in line]
    return re.sub(r"^\[\w+\] \[[\d.]+\] \[[^\]]*\]: ", "", errors[0])[-300:] if errors else ""


def _report_counter(report: Path, name: str) -> int:
    """Return counter ``name`` of a node's JSON report (0 while it is not written yet, or being replaced)."""
    try:
        value = json.loads(report.read_text()).get("counters", {}).get(name, 0)
    except (OSError, ValueError, AttributeError):
        return 0
    return int(value) if isinstance(value, int) else 0


def _recorded_stamps(report: Path) -> set[int]:
    try:
        return {int(frame[0]) for frame in json.loads(report.read_text())["frames"]}
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return set()


def run_graph(config: GraphConfig, env: dict[str, str] | None = None, timeout: float = 600.0,
              drain: float = 10.0, deployment: Deployment | None = None) -> GraphRun:
    """Play ``config.bag_path`` through the graph and write ``config.output_path`` only if every frame was answered.

    The recorder writes into a private temporary folder beside the output; the result is renamed into
    place (keeping the mode of a file it replaces) only when the recorder holds tracks for every image
    stamp of the bag and every process exited cleanly. Otherwise, and on any exit (an exception,
    Ctrl-C, SIGTERM turned into ``SystemExit``), the temporary folder is removed and an existing output
    is left as it was: a partial result never looks like a complete one.

    Parameters
    ----------
    config : what to run; ``output_path`` is the final result file
    env : environment of the processes (:func:`ros_environment` if not given)
    timeout : seconds the player may take
    drain : seconds, at most, to wait after the player for the last frames to be recorded
    deployment : where the processes run (see :func:`run_graphs`); None: here, on loopback

    Raises
    ------
    GraphError
        Naming the frames that were not answered, the processes that failed and their last error line.
    """
    return run_graphs([config], env, timeout, drain, deployment=deployment)[0]


@dataclass
class _Pipeline:
    """One camera's pipeline during a run: its graph, what it must answer, where its files go."""

    config: GraphConfig
    expected: list[int]
    work: Path | None = None
    graph: Graph | None = None
    reports: dict[str, Path] = field(default_factory=dict)
    started: float = 0.0

    @property
    def report(self) -> Path:
        return self.work / "recorder_report.json"

    @property
    def partial(self) -> Path:
        return self.work / Path(self.config.output_path).name

    @property
    def log_dir(self) -> Path:
        return Path(self.config.log_dir) if self.config.log_dir is not None else self.work / "logs"

    @property
    def drop_reports(self) -> dict[str, Path]:
        """Return the reports a live run reads its drops from: the nodes' own ``report_path``, else one of its own."""
        if not self.config.live:
            return {}
        return {name: self.reports.get(name, self.work / f"{name}_report.json") for name in REPORTING_NODES}

    @property
    def tracker_report(self) -> Path:
        """Return the tracker's report (its ``report_path``, else the run's own): its counters say what it paired."""
        return self.reports.get("tracker_node", self.work / "tracker_node_report.json")

    def unpaired(self) -> int:
        """Return the frames tracker_node tracked without their image (its ``unpaired_detections``; 0 unknown)."""
        return _report_counter(self.tracker_report, "unpaired_detections")

    def dropped(self) -> dict[str, int]:
        """Return the frames each node counted as dropped while busy so far (its report, rewritten as it runs)."""
        return {name: _report_counter(path, "frames_dropped_busy") for name, path in self.drop_reports.items()}

    def accounted(self) -> int:
        """Return the frames answered so far plus, in a live run, those counted as dropped."""
        return self.answered() + sum(self.dropped().values())

    def start_graph(self, env: dict[str, str], placement: Placement | None) -> Graph:
        """Make the graph of this pipeline, writing into its private folder (nothing started yet)."""
        parameters = {name: dict(values) for name, values in self.config.node_parameters.items()}
        for name, path in self.drop_reports.items():  # a live run counts its drops from the nodes' reports
            parameters.setdefault(name, {}).setdefault("report_path", str(path))
        # Every run reads the frames the tracker had to track without their image from its report.
        parameters.setdefault("tracker_node", {}).setdefault("report_path", str(self.tracker_report))
        parameters.setdefault("track_recorder", {}).update(report_path=str(self.report))
        parameters["track_recorder"].setdefault("flush_period", "0.5")
        for name in ("detection_node", "tracker_node"):  # a node that cannot configure ends the run at once
            parameters.setdefault(name, {}).setdefault("exit_on_configure_failure", "true")
        run_config = GraphConfig(**{**self.config.__dict__, "output_path": self.partial,
                                    "node_parameters": parameters, "log_dir": self.log_dir})
        self.graph = Graph(run_config, env, placement)
        return self.graph

    def answered(self) -> int:
        """Return how many of the expected frames the recorder holds so far."""
        return len(_recorded_stamps(self.report) & set(self.expected))

    def problems(self, player_code: int | None, failed: dict[str, int], codes: dict[str, int],
                 unfinished: str) -> list[str]:
        """Return what went wrong (empty: every frame answered, every process fine).

        ``unfinished`` says why the player may not have finished (the timeout, or another pipeline's failure).
        """
        recorded = _recorded_stamps(self.report)
        missing = [stamp for stamp in self.expected if stamp not in recorded]
        dropped = sum(self.dropped().values())
        if missing and self.config.live and len(missing) <= dropped:
            missing = []  # a live run's frames dropped while busy are counted, not lost
        problems = []
        if player_code is None and not failed:
            problems.append(unfinished)
        stopped_badly = {n: c for n, c in codes.items() if c != 0}
        if not failed and not missing and ("track_recorder" not in stopped_badly or self.partial.is_file()):
            # Every frame is recorded: a node that was slow to stop afterwards (killed on a loaded machine)
            # changed nothing in the result. That holds for the recorder too: it rewrites its result file
            # atomically and writes its report only after it, so a report holding every frame vouches for a
            # result file holding them, even when the recorder then hung in its shutdown and was killed.
            for name, code in stopped_badly.items():
                LOGGER.warning("%s exited with code %s after the run was complete; the result stands", name, code)
            stopped_badly = {}
        for name, code in (failed or stopped_badly).items():
            last = _last_error(self.log_dir / f"{name}.log")
            problems.append(f"{name} exited with code {code}" + (f": {last}" if last else ""))
        if missing:
            first = ", ".join(f"{stamp / 1e9:.3f}" for stamp in missing[:5])
            counted = f"; {dropped} counted as dropped while busy" if self.config.live else ""
            problems.insert(0, f"no tracks for {len(missing)} of {len(self.expected)} frames (stamps {first}"
                               f"{', ...' if len(missing) > 5 else ''} s{counted})")
        return problems or self.unwritten_reports() or self.unpaired_problems()  # said once the rest is fine

    def unpaired_problems(self) -> list[str]:
        """Return the problem of a scoring replay whose tracker tracked frames without their image.

        Such a frame was answered, but from the detections alone: the tracks are not what offline tracking gives,
        so a paced replay (meant for scoring) fails on it. An unpaced one (``max_unanswered`` 0, a fault test
        measuring what is lost) and a live run (which may lose frames) are only warned about.
        """
        unpaired = self.unpaired()
        if not unpaired:
            return []
        text = (f"tracker_node tracked {unpaired} of {len(self.expected)} frames without their image "
                "(unpaired_detections: it came too late or was lost), so the tracks are not what offline tracking "
                "gives")
        if self.config.live or not self.config.max_unanswered:
            LOGGER.warning("%s", text)
            return []
        return [text]

    def unwritten_reports(self) -> list[str]:
        """Return a problem per node that did not write its ``report_path`` during the run (it logs why)."""
        problems = []
        for name, path in self.reports.items():
            try:
                written = path.stat().st_mtime >= self.started
            except OSError:
                written = False
            if not written:
                try:
                    lines = (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()
                except OSError:
                    lines = []
                why = next((line.split("]: ", 1)[-1] for line in lines if "cannot write report_path" in line), "")
                problems.append(f"{name} did not write its report_path {path}" + (f" ({why})" if why else ""))
        return problems


def run_graphs(configs: Sequence[GraphConfig], env: dict[str, str] | None = None, timeout: float = 600.0,
               drain: float = 10.0, deployment: Deployment | None = None,
               show_progress: bool = False) -> list[GraphRun]:
    """Run several pipelines at once (one per camera, each in its own ROS namespace) and write every result or none.

    Each pipeline behaves as in :func:`run_graph`; the results are renamed into place only when every
    pipeline answered every frame of its bag. With a ``deployment``, the processes run where it places them
    (every pipeline the same way) and what it made is removed at the end whatever happens.

    Parameters
    ----------
    configs : one per pipeline, with distinct ``namespace`` and ``output_path`` when more than one
    env, timeout, drain : as in :func:`run_graph` (``timeout`` is for all the players together)
    deployment : where the processes run (:class:`Deployment`), or None to run here on loopback
    show_progress : draw a bar of the frames answered (on a terminal only)

    Raises
    ------
    GraphError
        Naming, per pipeline, the frames not answered and the processes that failed; nothing is written then.
    """
    from .progress import progress

    configs = list(configs)
    if not configs:
        raise GraphError("no pipeline to run")
    outputs = [write_destination(c.output_path) for c in configs]  # through a symlink, keeping it
    for what, values in (("--out", [str(o.resolve()) for o in outputs]), ("namespace", [c.namespace for c in configs])):
        if len(configs) > 1 and len(set(values)) < len(values):
            raise GraphError(f"{len(configs)} pipelines need distinct {what} values, got {', '.join(values)}")
    for output in outputs:
        check_destination(output)
    from .core import config_io

    for params_file in dict.fromkeys(c.params_file for c in configs if c.params_file is not None):
        try:  # what every node would refuse, or read otherwise than meant: before anything starts
            config_io.check_params_file(params_file)
        except ValueError as error:
            raise GraphError(f"--params-file {error}") from None
    pipelines = []
    for config in configs:
        transport, topic = image_input(Path(config.bag_path), config.image_topic, config.image_transport)
        config = dataclasses.replace(config, image_transport=transport)
        expected = bag_frame_stamps(Path(config.bag_path), topic)
        if not expected:
            raise GraphError(f"{config.bag_path} has no messages on {topic}: nothing to track")
        reports = report_paths(config)
        for name, path in reports.items():
            check_report_path(name, path)
        pipelines.append(_Pipeline(config, expected, reports=reports))
    env = env or ros_environment()
    deployed, profiles = False, Path(tempfile.mkdtemp(prefix="cnn-fct-dds-"))
    started = time.monotonic()
    try:
        placement = None
        if deployment is None:  # elsewhere each place is a machine of its own, with few processes
            env = many_process_environment(env, sum(len(graph_commands(p.config)) for p in pipelines), profiles)
        else:
            deployed = True
            placement = deployment.up(env)
        for pipeline, output in zip(pipelines, outputs):
            pipeline.work = Path(tempfile.mkdtemp(prefix=f".{output.name}.", suffix=".partial",
                                                  dir=output.parent or "."))
            pipeline.started = time.time() - 1.0  # file times: a report written during the run is newer
            pipeline.start_graph(env, placement)
        player_codes, failed, timed_out = [None] * len(pipelines), [{} for _ in pipelines], False
        total = sum(len(p.expected) for p in pipelines)
        try:
            for pipeline in pipelines:
                pipeline.graph.start_nodes()
            time.sleep(2.0)  # discovery's moment, once for all pipelines
            for pipeline in pipelines:
                pipeline.graph.start_player()
            with progress(total, "frames answered", enabled=show_progress) as bar:
                deadline = time.monotonic() + timeout
                while True:  # until every player is done, a node fails, or the time is up
                    player_codes = [p.graph.processes["bag_player"].poll() for p in pipelines]
                    answered = sum(p.answered() for p in pipelines)
                    bar.update_to(answered)
                    if deployment is not None:
                        deployment.tick(answered)
                    if all(code is not None for code in player_codes) or time.monotonic() >= deadline or \
                            any(name != "bag_player" for p in pipelines for name in p.graph.failed()):
                        break
                    time.sleep(0.2)
                timed_out = time.monotonic() >= deadline
                deadline = time.monotonic() + drain
                while all(code == 0 for code in player_codes) and time.monotonic() < deadline \
                        and not any(p.graph.failed() for p in pipelines):
                    answered = sum(p.answered() for p in pipelines)
                    bar.update_to(answered)
                    if deployment is not None:
                        deployment.tick(answered)
                    if sum(p.accounted() for p in pipelines) >= total:
                        break
                    time.sleep(0.2)
            failed = [p.graph.failed() for p in pipelines]  # what failed by itself, before being stopped
        finally:
            codes = [p.graph.stop() for p in pipelines]
        link_bytes = deployment.traffic() if deployment is not None else {}
        unfinished = f"bag_player did not finish within {timeout:g} s" if timed_out else \
            "stopped unfinished because another pipeline failed"
        messages = []
        for pipeline, code, failures, stopped in zip(pipelines, player_codes, failed, codes):
            problems = pipeline.problems(code, failures, stopped, unfinished)
            if problems:
                label = f"{pipeline.config.bag_path}" + (f" as {pipeline.config.namespace}"
                                                         if pipeline.config.namespace else "")
                messages.append(f"graph run on {label} failed: {'; '.join(problems)} (logs in {pipeline.log_dir})")
        if messages:
            written = f"{outputs[0]} was not written" if len(outputs) == 1 else \
                f"none of the {len(outputs)} results was written"
            raise GraphError(f"{'; '.join(messages)}; {written}")
        seconds = round(time.monotonic() - started, 1)
        runs = []
        for pipeline, output, stopped in zip(pipelines, outputs, codes):
            mode = stat.S_IMODE(output.stat().st_mode) if output.is_file() else 0o666 & ~umask()
            os.chmod(pipeline.partial, mode)
            os.replace(pipeline.partial, output)
            runs.append(GraphRun(output, len(pipeline.expected), seconds, stopped, link_bytes, pipeline.dropped()))
        return runs
    finally:
        for pipeline in pipelines:
            if pipeline.work is not None:
                shutil.rmtree(pipeline.work, ignore_errors=True)
        if deployed:
            deployment.down()
        shutil.rmtree(profiles, ignore_errors=True)
