# SPDX-License-Identifier: Apache-2.0
"""Network faults on the links between the hosts of a graph run (issue 14 §3), and their report.

Each fault runs the graph across three hosts (``camera,compute,consumer``, :mod:`cnn_fct_lab.hosts`) on
one synthetic bag, with the tracker's images best-effort (the node's default, as from a camera driver) and
every other link reliable. Kinds: packet loss (5 %) and delay (50 ms ± 10 ms) for the whole run, and the
camera host's link down for 2 s, once, a third of the way into the stream. Loss and delay are ``tc netem`` on
every link, both directions, where the kernel has ``sch_netem``; where it has not (``hosts.netem_unavailable``)
the same rows run through the userspace impairing switch (:mod:`cnn_fct_lab.impair_switch`, jumbo MTU, loss
and delay once per Ethernet frame between two hosts), with a fault-free row through that switch as their reference.
Per fault: frames sent, images that reached the tracker, frames answered and lost, latency, the time from
the link coming back to the first fresh frame answered, ID switches against the fault-free run, exit codes::

    cnn-fct-lab net-faults --out-dir net_faults_output --frames 100

The userspace switch's counts (frames forwarded, dropped, delayed; its CPU seconds) are a second table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .hosts import HostDeployment
from .impair_switch import Impairment

REPO = Path(__file__).resolve().parents[2]
HOSTS = ("camera", "compute", "consumer")


@dataclass(frozen=True)
class NetFault:
    """One fault on the hosts' links.

    Attributes
    ----------
    name : row label of the report
    netem : ``tc netem`` arguments applied to every link, both directions, for the whole run (empty: none)
    down_host : host whose link is taken down once (empty: none)
    down_seconds : how long it stays down
    down_after : fraction of the frames answered before it goes down, in (0, 1)
    impairment : the same loss or delay for the userspace switch (:mod:`cnn_fct_lab.impair_switch`): used
        instead of ``netem`` where the kernel has none, always when ``netem`` is empty (None: no switch)
    """

    name: str
    netem: tuple[str, ...] = ()
    impairment: Impairment | None = None
    down_host: str = ""
    down_seconds: float = 0.0
    down_after: float = 1 / 3

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("NetFault.name must not be empty")
        if self.down_host and not 0.0 < self.down_seconds <= 60.0:
            raise ValueError(f"NetFault.down_seconds must be in (0, 60] with a down_host, got {self.down_seconds}")
        if not 0.0 < self.down_after < 1.0:
            raise ValueError(f"NetFault.down_after must be in (0, 1), got {self.down_after}")
        if self.impairment is not None and not isinstance(self.impairment, Impairment):
            raise ValueError(f"NetFault.impairment must be None or an Impairment, got {self.impairment!r}")

    def through_switch(self, netem_missing: bool) -> bool:
        """Whether this fault runs through the userspace switch, given whether the kernel lacks netem."""
        return self.impairment is not None and (netem_missing or not self.netem)


#: The faults of the report, the fault-free run first (the reference for the ID switches and the equal tracks).
FAULTS = (NetFault("none"),
          NetFault("none, userspace switch", impairment=Impairment()),
          NetFault("5 % packet loss", netem=("loss", "5%"), impairment=Impairment(loss=0.05, seed=1)),
          NetFault("50 ms delay, 10 ms jitter", netem=("delay", "50ms", "10ms", "distribution", "normal"),
                   impairment=Impairment(delay_s=0.05, jitter_s=0.01, jitter="normal", seed=2)),
          NetFault("camera link down 2 s", down_host="camera", down_seconds=2.0))


@dataclass
class Injector:
    """The ``network_hook`` of :func:`cnn_fct_tracker.graph.run_graphs` that applies one fault.

    Attributes
    ----------
    fault : what to apply
    frames : frames the run answers in all (when to take the link down)
    through_switch : apply ``fault.impairment`` with the userspace switch instead of ``fault.netem``
    network : the network it was applied to (its ``switch_counts`` once the run is over)
    down_ns, up_ns : wall clock (``time.time_ns``) when the link went down and came back (0: not yet)
    """

    fault: NetFault
    frames: int
    through_switch: bool = False
    network: object = None
    down_ns: int = 0
    up_ns: int = 0
    _down_since: float = field(default=0.0, repr=False)

    def __call__(self, network, answered: int | None) -> None:
        """Apply the fault: netem or the switch once the network is up, the link down and up by the frames answered."""
        if answered is None:
            self.network = network
            if self.through_switch:
                network.impair(self.fault.impairment)
                return
            for host in network.config.names if self.fault.netem else ():
                network.netem(host, self.fault.netem)
            return
        if not self.fault.down_host or self.up_ns:
            return
        if not self.down_ns and answered >= self.fault.down_after * self.frames:
            network.set_link(self.fault.down_host, up=False)
            self.down_ns, self._down_since = time.time_ns(), time.monotonic()
        elif self.down_ns and time.monotonic() - self._down_since >= self.fault.down_seconds:
            network.set_link(self.fault.down_host, up=True)
            self.up_ns = time.time_ns()


def run_fault(fault: NetFault, bag: Path, sequence: Path, out: Path, fps: float, frames: int,
              through_switch: bool = False, socket_bytes: int = 0) -> dict:
    """Run the graph across :data:`HOSTS` on ``bag`` under ``fault``; return its row of the report.

    ``sequence`` is the bag's MOTChallenge folder (its ground truth scores the ID switches); files go to ``out``.
    ``through_switch``: apply the fault's impairment with the userspace switch (the row then has ``switch``:
    :func:`switch_summary` of its counts). ``socket_bytes``: Fast DDS's UDP socket buffers (0: the kernel's default).
    """
    from cnn_fct_tracker.core.data.evaluation import evaluate
    from cnn_fct_tracker.graph import GraphConfig, GraphError, latency_summary, ros_environment, run_graph

    out.mkdir(parents=True, exist_ok=True)
    published, report, result = out / "published.json", out / "tracker.json", out / "tracks.txt"
    # Unpaced (max_unanswered=0): what a fault loses is the measurement; a paced player would wait it out instead.
    config = GraphConfig(bag_path=bag, output_path=result, frame_rate=fps, log_dir=out / "logs",
                         params_file=REPO / "config" / "pipeline.yaml", max_unanswered=0,
                         node_parameters={"bag_player": {"publish_log_path": str(published)},
                                          "tracker_node": {"report_path": str(report),
                                                           "image_reliability": "best_effort"}})
    injector, error, codes = Injector(fault, frames, through_switch), "", {}
    environment = ros_environment()
    if socket_bytes:
        environment["FASTDDS_BUILTIN_TRANSPORTS"] = f"UDPv4?sockets_size={socket_bytes}"
    try:
        codes = run_graph(config, environment, timeout=300, drain=30,
                          deployment=HostDeployment(HOSTS, network_hook=injector)).exit_codes
    except GraphError as failure:  # measured, not hidden: the row says what failed
        error = str(failure)[:400]
    row = {"fault": fault.name + (", userspace switch" if through_switch and fault.netem else ""), "error": error,
           "exit_codes": codes}
    if through_switch and injector.network is not None and injector.network.switch_counts:
        row["switch"] = switch_summary(injector.network.switch_counts)
    if not report.is_file() or not published.is_file():
        return row
    summary = latency_summary(published, report, config.image_topic)
    counters = summary["counters"]
    row.update(sent=summary["frames_published"], images_reached_tracker=counters.get("images_in", 0),
               images_lost=summary["frames_published"] - counters.get("images_in", 0),
               detections_reached_tracker=counters.get("detections_in", 0), answered=summary["tracks_messages"],
               frames_lost=summary["frames_published"] - summary["tracks_messages"],
               latency_ms_p50=summary["latency_ms_median"], latency_ms_p95=summary["latency_ms_p95"])
    if injector.up_ns:
        row["recovery_s"] = recovery_seconds(published, report, config.image_topic, injector.up_ns)
        row["down_s"] = round((injector.up_ns - injector.down_ns) / 1e9, 2)
    if result.is_file():
        row["idsw"] = int(evaluate([sequence], [result]).metrics[sequence.name]["IDSW"])
        row["result_text"] = result.read_text()
    return row


def switch_summary(counts: dict) -> dict:
    """Return the totals of the userspace switch's ``counts`` (``HostNetwork.switch_counts``) for the report.

    ``camera_to_compute``: the direction the images take (port ``p0`` to ``p1``, hosts in :data:`HOSTS` order).
    """
    directions = counts["directions"].values()
    total = {key: sum(d[key] for d in directions) for key in ("forwarded", "dropped", "delayed", "bytes",
                                                               "send_errors")}
    images = counts["directions"].get("p0->p1", {})
    return total | {"kernel_dropped": sum(p["kernel_dropped"] for p in counts["ports"].values()),
                    "camera_to_compute": {key: images.get(key, 0) for key in ("forwarded", "dropped", "bytes")},
                    "held_at_stop": counts["held_at_stop"], "cpu_s": counts["cpu_s"], "wall_s": counts["wall_s"],
                    "exit_code": counts.get("exit_code")}


def switch_markdown(rows: list[dict]) -> str:
    """Return the table of what the userspace switch did in the rows that ran through it ('' when none did)."""
    columns = ("fault", "frames forwarded", "dropped (% of frames)", "delayed", "kernel dropped (buffer full)",
               "send errors", "camera → compute: frames (MB), dropped", "switch CPU s / wall s (% of a core)")
    lines = []
    for row in rows:
        s = row.get("switch")
        if not s:
            continue
        images = s["camera_to_compute"]
        lines.append(f"| {row['fault']} | {s['forwarded']} | {s['dropped']} "
                     f"({100 * s['dropped'] / max(1, s['dropped'] + s['forwarded']):.1f}) | {s['delayed']} | "
                     f"{s['kernel_dropped']} | {s['send_errors']} | {images['forwarded']} "
                     f"({images['bytes'] / 1e6:.1f}), {images['dropped']} | {s['cpu_s']:.1f} / {s['wall_s']:.1f} "
                     f"({100 * s['cpu_s'] / max(s['wall_s'], 1e-9):.0f}) |")
    return "\n".join(["| " + " | ".join(columns) + " |", "|---" * len(columns) + "|", *lines]) if lines else ""


def recovery_seconds(published: Path, report: Path, topic: str, up_ns: int) -> float | None:
    """Seconds from the link coming back (``up_ns``) to the first tracks of a frame published after it.

    The graph is live again then: what queued during the gap has been answered. None: no such frame.
    """
    images = {int(stamp): wall for stamp, wall in json.loads(published.read_text()).get(topic, {}).items()}
    fresh = [wall for stamp, wall, _ in json.loads(report.read_text())["frames"] if images.get(stamp, 0) > up_ns]
    return round((min(fresh) - up_ns) / 1e9, 2) if fresh else None


def markdown(rows: list[dict]) -> str:
    """Return the report's table (ID switches caused: against the fault-free run's, the first row)."""
    reference = rows[0].get("idsw")
    columns = ("fault", "frames sent", "images reached the tracker (lost)", "frames answered (lost)",
               "latency p50 / p95 (ms)", "link down (s)", "time to recover (s)", "ID switches caused",
               "tracks = fault-free run's", "exit codes")
    lines = ["| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]
    for row in rows:
        if "sent" not in row:
            lines.append(f"| {row['fault']} | {'not run' if row.get('skipped') else 'failed'}: {row['error']} "
                         "| | | | | | | | |")
            continue
        caused = "" if reference is None or "idsw" not in row else f"{row['idsw'] - reference:+d}"
        codes = "all 0" if row["exit_codes"] and not any(row["exit_codes"].values()) else (row["error"] or "")[:120]
        lines.append(f"| {row['fault']} | {row['sent']} | {row['images_reached_tracker']} ({row['images_lost']}) | "
                     f"{row['answered']} ({row['frames_lost']}) | {row['latency_ms_p50']:.0f} / "
                     f"{row['latency_ms_p95']:.0f} | {row.get('down_s', '')} | {row.get('recovery_s', '')} | "
                     f"{caused} | {'yes' if row.get('result_equals_fault_free') else 'no'} | {codes} |")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``cnn-fct-lab net-faults`` (and ``python -m cnn_fct_lab.net_faults``)."""
    parser.add_argument("--out-dir", type=Path, default=Path("net_faults_output"))
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--dds-socket-bytes", type=int, default=0,
                        help="Fast DDS's UDP socket buffers on the hosts (0: the kernel's default)")


def run_net_faults(out_dir: Path, *, frames=100, fps=25.0, dds_socket_bytes=0) -> tuple[list[dict], str]:
    """Run every fault of :data:`FAULTS` on one synthetic bag (``frames`` at ``fps``) into ``out_dir``.

    Returns the rows and why ``tc netem`` is unavailable ('' if it is). Raises ``ValueError`` before any run: no
    network namespaces, a bad option, an output folder this command did not write.
    """
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.graph import claim_output_dir, remove_earlier_output

    from .hosts import namespaces_unavailable, netem_unavailable

    reason = namespaces_unavailable()
    if reason:
        raise ValueError(f"network namespaces unavailable: {reason}")
    if not 0 <= dds_socket_bytes <= 1 << 30:
        raise ValueError(f"--dds-socket-bytes must be in [0, 2**30], got {dds_socket_bytes}")
    if frames < 1 or not fps > 0:  # before the folder is claimed: a refused run leaves nothing
        raise ValueError(f"--frames must be >= 1 and --fps > 0, got --frames {frames} --fps {fps}")
    out = claim_output_dir(Path(out_dir), "net-faults", program="cnn-fct-lab")
    for name in ("data", "bag", *(f"fault{k}" for k in range(len(FAULTS)))):
        if (out / name).exists():
            remove_earlier_output(out / name, out, "net-faults")
    sequence = generate(SynthConfig(name="NETF", num_frames=frames, frame_rate=fps, seed=0), out / "data")
    bag = mot2bag(sequence, out / "bag", BagOptions(start_time=1.0))
    netem = netem_unavailable()
    rows = []
    for index, fault in enumerate(FAULTS):
        through_switch = fault.through_switch(bool(netem))
        if fault.netem and netem and not through_switch:
            rows.append({"fault": fault.name, "error": netem, "skipped": True})
            continue
        rows.append(run_fault(fault, bag, sequence, out / f"fault{index}", fps, frames, through_switch,
                              dds_socket_bytes))
    reference = rows[0].get("result_text")
    for row in rows:
        text = row.pop("result_text", None)
        if text is not None:
            row["result_equals_fault_free"] = text == reference
    return rows, netem


def report_text(rows: list[dict], netem: str) -> str:
    """Return what the command prints: the rows as JSON, the faults' table and the userspace switch's."""
    parts = [json.dumps(rows, indent=2), markdown(rows)]
    if netem:
        parts.append(f"\ntc netem unavailable ({netem}): loss and delay through the userspace switch")
    parts.append(switch_markdown(rows))
    return "\n".join(parts)


def all_ran(rows: list[dict]) -> bool:
    """Tell whether every fault not skipped ran without error (exit code 0)."""
    return all(row.get("skipped") or not row["error"] for row in rows)


def main(argv: list[str] | None = None) -> int:
    """``python -m cnn_fct_lab.net_faults`` (as ``cnn-fct-lab net-faults``): run every fault, print JSON and tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        rows, netem = run_net_faults(args.out_dir, frames=args.frames, fps=args.fps,
                                     dds_socket_bytes=args.dds_socket_bytes)
    except ValueError as error:
        print(f"net_faults: error: {error}", file=sys.stderr)
        return 2
    print(report_text(rows, netem))
    return 0 if all_ran(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
