# SPDX-License-Identifier: Apache-2.0
"""K camera pipelines at once (``cnn-fct graph --cameras K``): frames answered, drops and latency per camera.

One synthetic 640x480 scene replayed at its native rate into K namespaces (/cam0 ...), with the default
params file (Otsu regions -> detection -> Kalman tracker on the images), optionally across hosts::

    .venv/bin/python tools/benchmarks/camera_scale.py --cameras 1,2,4,8 --frames 100 --out-dir camera_scale_output
    .venv/bin/python tools/benchmarks/camera_scale.py --cameras 2,4 --frames 100 --hosts camera,compute,consumer
    .venv/bin/python tools/benchmarks/camera_scale.py --cameras 8 --discovery-peers 64   # past 32 processes on one host
    .venv/bin/python tools/benchmarks/camera_scale.py --redraw     # the plot and report section from the saved results

A run that loses frames is measured, not refused: its frames answered and its drops are the result.
Prints one JSON document (per K: per camera and in total) and a Markdown table. Each run's rows are merged
into ``--results`` (a row of the same hosts and K replaced), from which the plot (``--plot``) and the section
of ``--report`` between ``<!-- camera-scale:start -->`` and ``<!-- camera-scale:end -->`` are rewritten.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
IMAGE_TOPIC = "/camera/image_raw"
SECTION_START, SECTION_END = "<!-- camera-scale:start -->", "<!-- camera-scale:end -->"
#: A camera keeps pace when it is answered at no less than this share of its rate and loses no frame.
KEEPS_PACE = 0.95


def camera_result(published_path: Path, report_path: Path, camera: str, expected: int) -> dict:
    """Return one camera's frames published and answered, drops, answered per second and latency.

    Parameters
    ----------
    published_path : the player's ``publish_log_path`` JSON (topic -> stamp -> wall ns)
    report_path : the tracker's ``report_path`` JSON (``frames``: [stamp ns, wall ns, processing ms])
    camera : its name (``cam0`` ...)
    expected : frames of the bag

    Returns
    -------
    dict
        ``answered_per_s`` is frames answered over the span from the first image published to the last tracks
        published; a camera that answered nothing (or whose files are missing: a process that never started)
        has 0 answered and None latencies.
    """
    from cnn_fct_tracker.graph import latency_summary

    published = json.loads(published_path.read_text()).get(IMAGE_TOPIC, {}) if published_path.is_file() else {}
    frames = json.loads(report_path.read_text()).get("frames", []) if report_path.is_file() else []
    row = {"camera": camera, "expected": expected, "published": len(published), "answered": len(frames),
           "dropped": expected - len(frames), "answered_per_s": 0.0, "first_published_ns": None,
           "last_answered_ns": None, "latency_ms_p50": None, "latency_ms_p95": None, "tracker_ms_p50": None}
    if not published or not frames:
        return row
    try:
        summary = latency_summary(published_path, report_path, IMAGE_TOPIC)
    except ValueError:  # answers that match no published image: no latency, still counted
        summary = None
    first, last = min(published.values()), max(wall for _, wall, _ in frames)
    row.update(first_published_ns=first, last_answered_ns=last,
               answered_per_s=round(len(frames) / max((last - first) / 1e9, 1e-9), 2))
    if summary is not None:
        row.update(latency_ms_p50=summary["latency_ms_median"], latency_ms_p95=summary["latency_ms_p95"],
                   tracker_ms_p50=summary["tracker_processing_ms_median"])
    return row


def measure(bag: Path, cameras: int, out: Path, fps: float, hosts: list[str] | None, expected: int,
            timeout: float, settle: float, discovery_peers: int | None = None) -> dict:
    """Run ``cameras`` pipelines on ``bag`` at once; return frames answered, drops and latency per camera.

    ``timeout`` bounds the players (all together), then the graph gets 15 s to answer what is in flight; a run
    that does not keep up is stopped and measured (``error`` says what the graph run reported). Each player
    waits ``settle`` seconds once it sees its graph connected, so that the pipelines still starting are not
    starved by the first ones already playing (with 8 cameras, 3 players waited out their 30 s discovery
    timeout while the other 5 played, with the default 1.5 s). ``discovery_peers``: run with
    :func:`cnn_fct_tracker.graph.loopback_peers_profile` (one host only).
    """
    from cnn_fct_tracker.dds import profile_variables
    from cnn_fct_tracker.graph import GraphConfig, GraphError, loopback_peers_profile, ros_environment, run_graphs

    out.mkdir(parents=True, exist_ok=True)
    configs = []
    for k in range(cameras):
        node_parameters = {"bag_player": {"publish_log_path": str(out / f"cam{k}_published.json"),
                                          "settle": str(settle)},
                           "tracker_node": {"report_path": str(out / f"cam{k}_tracker.json")}}
        configs.append(GraphConfig(bag_path=bag, output_path=out / f"cam{k}.txt", frame_rate=fps,
                                   params_file=REPO / "config" / "pipeline.yaml", namespace=f"/cam{k}",
                                   log_dir=out / f"logs_cam{k}", node_parameters=node_parameters))
    load_before = os.getloadavg()[0]
    cpu_before = os.times()
    started, error = time.monotonic(), ""
    try:
        env = ros_environment()
        if discovery_peers:
            env.update(profile_variables(loopback_peers_profile(out / "fastdds_peers.xml", discovery_peers)))
        deployment = None
        if hosts:
            from cnn_fct_lab.hosts import HostDeployment

            deployment = HostDeployment(hosts)
        run_graphs(configs, env, timeout=timeout, drain=15, deployment=deployment)
    except GraphError as failure:  # frames lost or too slow: measured, not refused
        error = str(failure)[:300]
    seconds = time.monotonic() - started
    cpu_after = os.times()
    # The graph's processes are this process's children, waited for when the run stops them.
    cpu = sum(getattr(cpu_after, f) - getattr(cpu_before, f) for f in ("children_user", "children_system"))
    per_camera = [camera_result(out / f"cam{k}_published.json", out / f"cam{k}_tracker.json", f"cam{k}", expected)
                  for k in range(cameras)]
    return {"cameras": cameras, "hosts": hosts or [], "fps": fps, "frames": expected, "settle_seconds": settle,
            "discovery_peers": discovery_peers,
            "run_seconds": round(seconds, 1),
            "graph_cpu_seconds": round(cpu, 1), "error": error, "load_average_1min_before": round(load_before, 2),
            "load_average_1min_after": round(os.getloadavg()[0], 2), "per_camera": per_camera}


def active_intervals(result: dict) -> list[tuple[int, int]]:
    """Return each answering camera's [first image published, last tracks published] span in ns."""
    return [(c["first_published_ns"], c["last_answered_ns"]) for c in result["per_camera"]
            if c["first_published_ns"] is not None and c["last_answered_ns"] is not None]


def most_at_once(intervals: list[tuple[int, int]]) -> int:
    """Return the most of ``intervals`` (ns) open at the same instant (one ending as another starts: not both)."""
    events = sorted([(start, 1) for start, _ in intervals] + [(end, -1) for _, end in intervals])
    open_now = most = 0
    for _, step in events:  # at the same instant an end (-1) sorts before a start
        open_now += step
        most = max(most, open_now)
    return most


def summary(result: dict) -> dict:
    """Return one run's totals: frames, drops, answered per second (slowest, mean, total), worst latencies.

    The total rate is the sum of the cameras' rates, each over its own span (first image published to last
    tracks published): what the graph answered while running them; ``at_once`` is the most cameras being
    answered at the same time (fewer than K when some started late) and ``start_spread_s`` the seconds between
    the first camera's first image and the last camera's; latencies are the worst camera's (None when none
    has one).
    """
    cams = result["per_camera"]
    rates = [c["answered_per_s"] for c in cams]
    intervals = active_intervals(result)
    answered = sum(c["answered"] for c in cams)
    spread = (max(i[0] for i in intervals) - min(i[0] for i in intervals)) / 1e9 if intervals else None

    def worst(key: str) -> float | None:
        values = [c[key] for c in cams if c[key] is not None]
        return max(values) if values else None

    return {"cameras": result["cameras"], "where": where(result), "answered": answered,
            "published": sum(c["published"] for c in cams), "expected": sum(c["expected"] for c in cams),
            "dropped": sum(c["dropped"] for c in cams), "per_camera_min": min(rates), "per_camera_mean":
            sum(rates) / len(rates), "total_per_s": sum(rates),
            "latency_ms_p50": worst("latency_ms_p50"), "latency_ms_p95": worst("latency_ms_p95"),
            "tracker_ms_p50": worst("tracker_ms_p50"), "start_spread_s": spread,
            "at_once": most_at_once(intervals)}


def where(result: dict) -> str:
    """Return ``one host (loopback)`` or ``N hosts``, with the discovery peers range when one was set."""
    name = f"{len(result['hosts'])} hosts" if result["hosts"] else "one host (loopback)"
    peers = result.get("discovery_peers")
    return f"{name}, {peers} discovery peers" if peers else name


def where_order(result: dict) -> tuple[int, int]:
    """Sort key of :func:`where`: one host first, the default discovery before a raised one."""
    return len(result["hosts"]), result.get("discovery_peers") or 0


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def markdown(results: list[dict]) -> str:
    """Return the table of the report: one row per run (where, K), the worst camera's latency."""
    lines = ["| where | cameras | answered / published | answered per s: per camera (slowest / mean) / total | "
             "dropped | latency p50 / p95 (ms, worst camera) | tracker p50 (ms, worst camera) | "
             "at once (most) / start spread (s) | graph CPU s / wall s | load average before / after |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for result in results:
        s = summary(result)
        tracker = "-" if s["tracker_ms_p50"] is None else f"{s['tracker_ms_p50']:.1f}"
        spread = "-" if s["start_spread_s"] is None else f"{s['at_once']} / {s['start_spread_s']:.1f}"
        lines.append(f"| {s['where']} | {s['cameras']} | {s['answered']} / {s['published']} | "
                     f"{s['per_camera_min']:.1f} / {s['per_camera_mean']:.1f} / {s['total_per_s']:.1f} | "
                     f"{s['dropped']} | {_ms(s['latency_ms_p50'])} / {_ms(s['latency_ms_p95'])} | "
                     f"{tracker} | {spread} | "
                     f"{result['graph_cpu_seconds']:.0f} / {result['run_seconds']:.0f} | "
                     f"{result['load_average_1min_before']:.1f} / {result['load_average_1min_after']:.1f} |")
    return "\n".join(lines)


def merge(saved: list[dict], new: list[dict]) -> list[dict]:
    """Return ``saved`` with ``new`` merged in: a run of the same where (hosts, discovery) and K replaces the saved one.

    Sorted by where (one host first) then K.
    """
    rows = {(where(r), r["cameras"]): r for r in saved}
    rows.update({(where(r), r["cameras"]): r for r in new})
    return sorted(rows.values(), key=lambda r: (where_order(r), where(r), r["cameras"]))


def saturation(results: list[dict]) -> dict[str, tuple[int | None, int | None]]:
    """Per where: the largest K whose every camera keeps pace and the smallest K where one does not.

    A camera keeps pace when it is answered at ``KEEPS_PACE`` of its rate or more and drops no frame;
    None when every K (or none) keeps pace.
    """
    by_where: dict[str, list[tuple[int, bool]]] = {}
    for result in results:
        s = summary(result)
        keeps = s["dropped"] == 0 and s["per_camera_min"] >= KEEPS_PACE * result["fps"]
        by_where.setdefault(s["where"], []).append((s["cameras"], keeps))
    out = {}
    for name, points in by_where.items():
        points.sort()
        failing = [k for k, keeps in points if not keeps]
        first_fail = failing[0] if failing else None
        keeping = [k for k, keeps in points if keeps and (first_fail is None or k < first_fail)]
        out[name] = (keeping[-1] if keeping else None, first_fail)
    return out


def saturation_sentence(results: list[dict]) -> str:
    """Return one sentence per where: up to which K every camera keeps pace, from which K it does not."""
    sentences = []
    for name, (last_ok, first_fail) in saturation(results).items():
        rows = {summary(r)["cameras"]: summary(r) for r in results if where(r) == name}
        if first_fail is None:
            sentences.append(f"{name}: every camera keeps pace up to K = {last_ok}, the largest K measured.")
            continue
        s = rows[first_fail]
        kept = f"every camera keeps pace up to K = {last_ok}; " if last_ok is not None else ""
        sentences.append(f"{name}: {kept}at K = {first_fail} the slowest camera is answered at "
                         f"{s['per_camera_min']:.1f} frames/s ({s['total_per_s']:.1f} in total), p95 latency "
                         f"{_ms(s['latency_ms_p95'])} ms, {s['dropped']} of {s['expected']} frames not answered.")
    return " ".join(sentences)


def notes(results: list[dict]) -> str:
    """Return a sentence per run that was not K cameras at once or in which cameras lost frames."""
    sentences = []
    for result in results:
        s = summary(result)
        label = f"K = {s['cameras']} ({s['where']})"
        if s["at_once"] < s["cameras"]:
            sentences.append(f"{label}: at most {s['at_once']} of the {s['cameras']} cameras were being answered at "
                             f"the same time (start spread {s['start_spread_s']:.0f} s), so its total adds rates "
                             f"measured {s['at_once']} at a time or fewer.")
        lost = [c for c in result["per_camera"] if c["dropped"]]
        if lost:
            sentences.append(f"{label}: frames answered by the cameras that lost some: "
                             + ", ".join(f"{c['camera']} {c['answered']} of {c['expected']}" for c in lost) + ".")
    return " ".join(sentences)


def plot(results: list[dict], path: Path) -> None:
    """Draw the scale curve: answered per s per camera and in total, latency p50/p95 and drops against K."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    figure, axes = plt.subplots(2, 2, figsize=(10, 7.4), dpi=110)
    (per_camera, total), (latency, drops) = axes
    fps = results[0]["fps"] if results else 0.0
    names = list(dict.fromkeys(where(r) for r in sorted(results, key=where_order)))
    colours = dict(zip(names, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")))
    for name, colour in colours.items():
        rows = sorted((summary(r) for r in results if where(r) == name), key=lambda s: s["cameras"])
        ks = [s["cameras"] for s in rows]
        per_camera.plot(ks, [s["per_camera_mean"] for s in rows], "o-", color=colour)
        per_camera.plot(ks, [s["per_camera_min"] for s in rows], "v--", color=colour)
        total.plot(ks, [s["total_per_s"] for s in rows], "o-", color=colour)
        for s in rows:  # a total not measured with all K at once says so on the plot
            if s["at_once"] < s["cameras"]:
                total.annotate(f"{s['at_once']} at once", (s["cameras"], s["total_per_s"]), fontsize=7,
                               textcoords="offset points", xytext=(-40, 6), color=colour)
        for key, style in (("latency_ms_p50", "o-"), ("latency_ms_p95", "^--")):
            points = [(s["cameras"], s[key]) for s in rows if s[key] is not None]
            latency.plot([p[0] for p in points], [p[1] for p in points], style, color=colour)
        drops.plot(ks, [100.0 * s["dropped"] / max(s["expected"], 1) for s in rows], "o-", color=colour)
    all_k = sorted({r["cameras"] for r in results})
    per_camera.axhline(fps, color="grey", linewidth=1, linestyle=":")
    total.plot(all_k, [k * fps for k in all_k], ":", color="grey")

    def key(label: str, style: str, colour: str = "black") -> Line2D:  # legend of a line style, not a series
        return Line2D([], [], color=colour, linestyle=style.lstrip("ov^"), marker=style[0] if style[0] in "ov^" else "",
                      label=label)

    legends = {per_camera: [key("mean", "o-"), key("slowest", "v--"), key(f"camera rate {fps:g}", ":", "grey")],
               total: [key("K x camera rate", ":", "grey")], latency: [key("p50", "o-"), key("p95", "^--")]}
    for axis, title, ylabel in ((per_camera, "Answered per camera", "frames/s"),
                                (total, "Answered in total", "frames/s"),
                                (latency, "Latency (worst camera)", "ms, image published -> tracks"),
                                (drops, "Frames not answered", "% of the frames")):
        axis.set_xscale("log", base=2)
        axis.set_xticks(all_k, [str(k) for k in all_k])
        axis.set_xlabel("cameras K")
        axis.set_ylabel(ylabel)
        axis.set_title(title)
        axis.grid(True, which="both", alpha=0.3)
        if axis in legends:
            axis.legend(handles=legends[axis], fontsize=7, loc="upper left" if axis is not per_camera else "lower left")
    figure.legend(handles=[Line2D([], [], color=c, marker="o", label=n) for n, c in colours.items()],
                  loc="upper center", bbox_to_anchor=(0.5, 0.955), ncol=max(len(colours), 1), fontsize=8, frameon=False)
    latency.set_yscale("log")
    per_camera.set_ylim(bottom=0)
    total.set_ylim(bottom=0)
    drops.set_ylim(bottom=0)
    figure.suptitle(f"K camera pipelines at once, 640x480 at {fps:g} FPS (cnn-fct graph --cameras K)")
    figure.tight_layout(rect=(0, 0, 1, 0.93))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)


def machine() -> dict:
    """Return this machine's CPU count, CPU model and platform (for the report)."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:  # not Linux: the platform's name will do
        pass
    return {"cpus": os.cpu_count(), "cpu": model, "platform": platform.platform(), "python": platform.python_version()}


def report_section(saved: dict, plot_name: str) -> str:
    """Return the benchmark report's camera-scale section (between its markers) for the saved results.

    Parameters
    ----------
    saved : ``{"machine": dict, "commands": [str], "runs": [measure() result]}``
    plot_name : the plot's path relative to the report
    """
    runs = saved["runs"]
    info = saved.get("machine", {})
    commands = "\n".join(saved.get("commands", []))
    frames = sorted({r["frames"] for r in runs})
    fps = sorted({r["fps"] for r in runs})
    return f"""{SECTION_START}
## K cameras at once (issue 14 §2, the scale curve)

`cnn-fct graph BAG --cameras K`: one synthetic 640×480 scene ({", ".join(map(str, frames))} frames) replayed at its
native {", ".join(f"{f:g}" for f in fps)} FPS into K ROS namespaces at once, each a full pipeline (player,
segmentation, regions detection, Kalman tracker on the images, recorder: 5 processes per camera), default params
file. Answered per second = a camera's frames answered over the span from its first image published to its last
tracks published; total = the sum of the cameras' rates. Latency = image published by the player → tracks
published by the tracker (`graph.latency_summary`), the worst camera's. Dropped = frames of the bag never answered
(the players stop at the run's timeout, then the graph has 15 s to answer what is in flight). Each player starts
once it has seen its pipeline connected for 1.5 + K s, so that the pipelines still starting are not starved by
those already playing (or after 30 s anyway); start spread = first image of the last camera to start − first
image of the first; at once = the most cameras being answered at the same time. Graph CPU s = user + system
time of all the run's processes, start-up included. Machine: {info.get("cpus", "?")} cores
({info.get("cpu", "?")}), {info.get("platform", "?")}, **shared with other work** (1-minute load average before
and after each run in the last column), so these are one run each, not a controlled benchmark. Written by
`tools/benchmarks/camera_scale.py` from `docs/camera_scale.json`; reproduce with:

```bash
{commands}
```

{markdown(runs)}

![K cameras at once: frames answered per camera and in total, latency, frames not answered]({plot_name})

**Where it saturates** (a camera keeps pace when answered at ≥ {KEEPS_PACE:.0%} of its rate with no frame lost):
{saturation_sentence(runs)} {notes(runs)}

**Past that.** The cores are the limit: every camera costs its own 5 processes, and the images are decoded,
segmented and tracked per camera. The graph spreads over hosts unchanged (`--hosts camera,compute,consumer`: the
same nodes, the same topics, DDS carrying the images over UDP instead of shared memory); the rows "3 hosts" are
that placement with the hosts as network namespaces of this machine, so they share its 2 cores and show the cost
of the network path, not the gain. On real machines the next step is a compute host per group of cameras
(today every pipeline spans the same hosts; a placement per camera is not implemented). On one host, past 32
processes (more than 6 cameras) the default discovery does not connect every process: with
`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, rmw_fastrtps announces each participant to the first 32 participant
ports of 127.0.0.1 only (`maxInitialPeersRange = 32`); `--discovery-peers 64` runs the graph with a Fast DDS
profile that raises it (a loopback-only UDP transport), so that all K pipelines start together.
{SECTION_END}
"""


def replace_section(text: str, section: str) -> str:
    """Return ``text`` with its camera-scale section replaced by ``section`` (appended at the end if it has none)."""
    if SECTION_START in text and SECTION_END in text:
        start, end = text.index(SECTION_START), text.index(SECTION_END) + len(SECTION_END)
        return text[:start] + section.strip("\n") + text[end:]
    return text.rstrip("\n") + "\n\n" + section.strip("\n") + "\n"


def write_outputs(saved: dict, results_path: Path, report_path: Path, plot_path: Path) -> None:
    """Save the results, draw the plot and rewrite the report's section (the plot linked relative to the report)."""
    results_path.write_text(json.dumps(saved, indent=2) + "\n")
    plot(saved["runs"], plot_path)
    plot_name = os.path.relpath(plot_path.resolve(), report_path.resolve().parent)
    report = report_path.read_text() if report_path.is_file() else ""
    report_path.write_text(replace_section(report, report_section(saved, plot_name)))


def load_saved(path: Path) -> dict:
    """Return the saved results at ``path`` (an empty record when the file does not exist).

    Raises
    ------
    ValueError
        Naming the file, when it is not a camera-scale results JSON.
    """
    if not path.is_file():
        return {"machine": {}, "commands": [], "runs": []}
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"--results {path}: not JSON ({error})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("runs"), list):
        raise ValueError(f"--results {path}: not a camera_scale results file (no 'runs' list)")
    return saved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", default="1,2,4,8", help="comma list of K")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--fps", type=float, default=25.0, help="the scene's native rate (replayed at it)")
    parser.add_argument("--hosts", default=None, help="comma list of host names (as cnn-fct graph --hosts)")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds for the players of one K (all together)")
    parser.add_argument("--settle", type=float, default=None,
                        help="seconds each player waits once its graph is connected (default 1.5 + K)")
    parser.add_argument("--discovery-peers", type=int, default=None,
                        help="one host only: let each process announce itself to this many local participants "
                        "(rmw_fastrtps's LOCALHOST discovery reaches 32)")
    parser.add_argument("--out-dir", type=Path, default=Path("camera_scale_output"))
    parser.add_argument("--results", type=Path, default=REPO / "docs" / "camera_scale.json",
                        help="saved results this run is merged into")
    parser.add_argument("--report", type=Path, default=REPO / "docs" / "benchmark_report.md",
                        help="Markdown report whose camera-scale section is rewritten")
    parser.add_argument("--plot", type=Path, default=REPO / "docs" / "plot_camera_scale.png")
    parser.add_argument("--no-save", action="store_true", help="only print: no results, plot or report written")
    parser.add_argument("--redraw", action="store_true", help="measure nothing: plot and report from --results")
    args = parser.parse_args(argv)
    try:
        counts = [int(k) for k in args.cameras.split(",")]
    except ValueError:
        print(f"camera_scale: --cameras must be a comma list of integers, got {args.cameras!r}", file=sys.stderr)
        return 2
    if any(not 1 <= k <= 16 for k in counts):
        print(f"camera_scale: --cameras must be in 1..16, got {args.cameras!r}", file=sys.stderr)
        return 2
    for name, value, low in (("--frames", args.frames, 1), ("--fps", args.fps, 1e-3), ("--timeout", args.timeout, 1),
                             ("--settle", 0.0 if args.settle is None else args.settle, 0.0)):
        if not value >= low:
            print(f"camera_scale: {name} must be at least {low:g}, got {value:g}", file=sys.stderr)
            return 2
    if args.discovery_peers is not None and not (33 <= args.discovery_peers <= 1000 and not args.hosts):
        print(f"camera_scale: --discovery-peers must be in 33..1000 and without --hosts (the hosts discover over "
              f"their subnet), got {args.discovery_peers}{' with --hosts' if args.hosts else ''}", file=sys.stderr)
        return 2
    try:
        saved = load_saved(args.results) if not args.no_save else {"machine": {}, "commands": [], "runs": []}
    except ValueError as error:
        print(f"camera_scale: {error}", file=sys.stderr)
        return 2
    if args.redraw:
        if not saved["runs"]:
            print(f"camera_scale: --redraw: no runs in {args.results}", file=sys.stderr)
            return 2
        write_outputs(saved, args.results, args.report, args.plot)
        print(markdown(saved["runs"]))
        return 0

    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.graph import claim_output_dir, remove_earlier_output

    hosts = args.hosts.split(",") if args.hosts else None
    prefix = ("hosts-" if hosts else "") + (f"peers{args.discovery_peers}-" if args.discovery_peers else "")
    try:
        out = claim_output_dir(args.out_dir, "camera-scale", program="benchmarks/camera_scale.py")
    except ValueError as error:
        print(f"camera_scale: {error}", file=sys.stderr)
        return 2
    for name in ("data", "bag", *(f"{prefix}K{k}" for k in counts)):
        if (out / name).exists():
            remove_earlier_output(out / name, out, "camera-scale")
    root = generate(SynthConfig(name="SCALE", num_frames=args.frames, frame_rate=args.fps, seed=0), out / "data")
    bag = mot2bag(root, out / "bag", BagOptions(start_time=1.0))
    results = [measure(bag, k, out / f"{prefix}K{k}", args.fps, hosts, args.frames, args.timeout,
                       args.settle if args.settle is not None else 1.5 + k, args.discovery_peers) for k in counts]
    print(json.dumps(results, indent=2))
    print(markdown(results))
    if not args.no_save:
        command = ".venv/bin/python tools/benchmarks/camera_scale.py " + shlex.join(
            [a for a in (argv if argv is not None else sys.argv[1:])])
        saved["machine"] = machine()
        saved["commands"] = [c for c in saved.get("commands", []) if c != command] + [command]
        saved["runs"] = merge(saved["runs"], results)
        write_outputs(saved, args.results, args.report, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
