# SPDX-License-Identifier: Apache-2.0
"""An impairing Ethernet switch in userspace: packet loss and delay where the kernel has no ``sch_netem``.

A learning switch over AF_PACKET raw sockets, one bound to each port (a veth end in the switch namespace of
:class:`cnn_fct_lab.hosts.HostNetwork`, taken out of the kernel bridge). Every Ethernet frame a port
receives goes to the port its destination MAC was last seen on, or to every other port (broadcast, multicast,
unknown); never back to the port it came from. Each copy is dropped with probability ``loss`` and otherwise
held for ``delay`` plus jitter (uniform in ``delay ± jitter`` or normal with standard deviation ``jitter``,
never below 0) in a heap of due frames; the poll timeout is the time to the next due frame. So loss and delay
are per Ethernet frame and per direction, applied once between two hosts (``tc netem`` on both ends of a link
applies them twice), and frames can overtake each other under jitter, as with netem.

Run in the switch namespace (the hosts' links at a jumbo MTU so that a 64 KB DDS fragment is one frame)::

    ip netns exec SWITCH python -m cnn_fct_lab.impair_switch --ports p0,p1,p2 --loss 0.05 \
        --delay-ms 50 --jitter-ms 10 --jitter normal --seed 0 --counts counts.json

On SIGTERM (or once the process that started it has died) it writes what it did as JSON to ``--counts``
(frames forwarded / dropped / delayed per direction, frames the kernel dropped before the switch read them,
its own CPU seconds) and exits 0. It prints ``ready`` once its sockets are bound.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import resource
import select
import signal
import socket
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4  # sll_pkttype of a copy of a frame the interface sent (ours included)
_SOL_PACKET = 263
_PACKET_STATISTICS = 6
_PACKET_IGNORE_OUTGOING = 23  # Linux >= 4.20: the kernel stops queueing the outgoing copies at all
_PACKET_AUXDATA = 8
_TP_STATUS_CSUMNOTREADY = 1 << 3
_AUXDATA = struct.Struct("IIIHHHH")  # struct tpacket_auxdata: tp_status first
#: Where the checksum field is in the L4 header, by IP protocol (UDP, TCP).
_CHECKSUM_AT = {17: 6, 6: 16}
JITTERS = ("uniform", "normal")
#: Largest frame a port can carry: a 65535-byte MTU (veth's most) and the Ethernet header, with room for a VLAN tag.
MAX_FRAME = 65535 + 18
#: Longest the switch sleeps without a frame due (how soon it notices SIGTERM).
_IDLE_S = 0.2


@dataclass(frozen=True)
class Impairment:
    """What the switch does to each frame it forwards (once between two hosts, each direction alike).

    Attributes
    ----------
    loss : probability in [0, 1) that a frame is dropped
    delay_s : seconds every frame is held, in [0, 10]
    jitter_s : spread of the delay, in [0, 10] seconds: half-width (uniform) or standard deviation (normal)
    jitter : ``uniform`` (delay ± jitter) or ``normal``; the delay never goes below 0
    seed : seed of the random draws (loss, jitter), so a run can be repeated
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter: str = "uniform"
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"Impairment.loss must be in [0, 1), got {self.loss}")
        for name in ("delay_s", "jitter_s"):
            if not 0.0 <= getattr(self, name) <= 10.0:
                raise ValueError(f"Impairment.{name} must be in [0, 10] seconds, got {getattr(self, name)}")
        if self.jitter not in JITTERS:
            raise ValueError(f"Impairment.jitter must be one of {', '.join(JITTERS)}, got {self.jitter!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Impairment.seed must be an integer >= 0, got {self.seed!r}")

    def arguments(self) -> list[str]:
        """Return the command-line options of ``python -m cnn_fct_lab.impair_switch`` for this impairment."""
        return ["--loss", repr(self.loss), "--delay-ms", repr(self.delay_s * 1e3),
                "--jitter-ms", repr(self.jitter_s * 1e3), "--jitter", self.jitter, "--seed", str(self.seed)]


@dataclass
class Direction:
    """What the switch did with the frames from one port to another.

    Attributes
    ----------
    forwarded : frames sent out (after their delay)
    dropped : frames dropped by the loss draw
    delayed : frames held in the heap before being sent (every frame when the delay is above 0)
    bytes : bytes of the frames forwarded
    send_errors : frames the kernel refused to send (the port down, its queue full)
    """

    forwarded: int = 0
    dropped: int = 0
    delayed: int = 0
    bytes: int = 0
    send_errors: int = 0


@dataclass
class PortCounts:
    """What one port received.

    Attributes
    ----------
    received : frames the host sent into its link that the switch read
    outgoing_ignored : copies of frames the port sent (PACKET_OUTGOING), never forwarded
    kernel_dropped : frames the kernel dropped because the switch's socket buffer was full (PACKET_STATISTICS)
    receive_errors : errors reading the socket (ENETDOWN once when the port goes down)
    checksums_completed : frames whose L4 checksum the switch filled in (see :func:`complete_checksum`)
    """

    received: int = 0
    outgoing_ignored: int = 0
    kernel_dropped: int = 0
    receive_errors: int = 0
    checksums_completed: int = 0


@dataclass
class ImpairSwitch:
    """The switch's logic, on any sockets with ``send(bytes)`` (no I/O of its own: :func:`serve` drives it).

    Parameters
    ----------
    ports : one socket per port, in port order (port ``i`` is ``ports[i]``)
    impairment : the loss and delay applied to every forwarded copy
    rng : the random draws (loss first, then the delay, per copy)
    names : port names for the counts (default ``p0``, ``p1``, ...)
    """

    ports: Sequence
    impairment: Impairment
    rng: np.random.Generator
    names: Sequence[str] = ()
    directions: dict[tuple[int, int], Direction] = field(default_factory=dict)
    port_counts: list[PortCounts] = field(default_factory=list)
    _where: dict[bytes, int] = field(default_factory=dict, repr=False)
    _due: list = field(default_factory=list, repr=False)
    _sequence: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        if len(self.ports) < 2:
            raise ValueError(f"ImpairSwitch.ports: a switch needs 2 ports or more, got {len(self.ports)}")
        self.names = tuple(self.names) or tuple(f"p{i}" for i in range(len(self.ports)))
        if len(self.names) != len(self.ports):
            raise ValueError(f"ImpairSwitch.names: {len(self.names)} names for {len(self.ports)} ports")
        self.port_counts = [PortCounts() for _ in self.ports]
        self.directions = {(i, o): Direction() for i in range(len(self.ports)) for o in range(len(self.ports))
                           if i != o}

    def receive(self, port: int, frame: bytes, pkttype: int, now: float) -> None:
        """Take ``frame`` (a whole Ethernet frame) read on ``port`` at ``now`` (monotonic seconds): drop, hold or send.

        ``pkttype`` is the ``sll_pkttype`` of the read; a PACKET_OUTGOING copy is counted and ignored.
        """
        counts = self.port_counts[port]
        if pkttype == PACKET_OUTGOING:
            counts.outgoing_ignored += 1
            return
        counts.received += 1
        if len(frame) < 14:
            return  # not an Ethernet frame: nothing to forward it by
        destination, source = frame[:6], frame[6:12]
        if not source[0] & 1:
            self._where[source] = port  # learnt: frames to this MAC go to this port only
        known = None if destination[0] & 1 else self._where.get(destination)
        if known == port:
            return  # the destination is on the port the frame came from: the wire delivered it already
        outputs = [known] if known is not None else [o for o in range(len(self.ports)) if o != port]
        impairment = self.impairment
        for output in outputs:
            direction = self.directions[(port, output)]
            if impairment.loss and self.rng.random() < impairment.loss:
                direction.dropped += 1
                continue
            hold = self._delay()
            if hold <= 0.0:
                self._send(port, output, frame)
                continue
            direction.delayed += 1
            self._sequence += 1  # ties keep their order of arrival
            heapq.heappush(self._due, (now + hold, self._sequence, port, output, frame))

    def _delay(self) -> float:
        impairment = self.impairment
        if not impairment.jitter_s:
            return impairment.delay_s
        if impairment.jitter == "normal":
            return max(0.0, float(self.rng.normal(impairment.delay_s, impairment.jitter_s)))
        return max(0.0, float(self.rng.uniform(impairment.delay_s - impairment.jitter_s,
                                               impairment.delay_s + impairment.jitter_s)))

    def _send(self, source: int, output: int, frame: bytes) -> None:
        direction = self.directions[(source, output)]
        try:
            self.ports[output].send(frame)
        except OSError:  # the port is down or its queue full: the frame is lost there, as on a wire
            direction.send_errors += 1
            return
        direction.forwarded += 1
        direction.bytes += len(frame)

    def send_due(self, now: float) -> int:
        """Send every held frame due by ``now``; return how many were due."""
        sent = 0
        while self._due and self._due[0][0] <= now:
            _, _, source, output, frame = heapq.heappop(self._due)
            self._send(source, output, frame)
            sent += 1
        return sent

    def timeout(self, now: float) -> float | None:
        """Seconds from ``now`` until the next held frame is due (0 when overdue), None when none is held."""
        return max(0.0, self._due[0][0] - now) if self._due else None

    @property
    def held(self) -> int:
        """Frames held, not yet due."""
        return len(self._due)

    def counts(self) -> dict:
        """Return what the switch did: per direction ``"p0->p1"`` and per port, as JSON-ready dicts."""
        return {"impairment": vars(self.impairment) | {}, "held_at_stop": self.held,
                "directions": {f"{self.names[i]}->{self.names[o]}": vars(d) | {}
                               for (i, o), d in self.directions.items()},
                "ports": {name: vars(c) | {} for name, c in zip(self.names, self.port_counts)}}


def complete_checksum(frame: bytes) -> bytes:
    """Return ``frame`` with its UDP or TCP checksum filled in, as a NIC does for a checksum-offloading sender.

    A host's stack leaves the checksum of a packet it sends on a veth to the device (CHECKSUM_PARTIAL: the field
    holds the pseudo-header's sum only); the kernel bridge passes that state on, a frame re-sent from userspace
    cannot, and the receiver would drop it as corrupt. The sum runs from the L4 header to the end, the field's
    partial sum included. Frames that are not unfragmented IPv4/IPv6 UDP/TCP come back unchanged.

    Parameters
    ----------
    frame : a whole Ethernet frame (an 802.1Q tag allowed)
    """
    start = 18 if frame[12:14] == b"\x81\x00" else 14
    ethertype = frame[start - 2:start]
    if ethertype == b"\x08\x00" and len(frame) >= start + 20:
        if struct.unpack_from("!H", frame, start + 6)[0] & 0x3FFF:
            return frame  # a fragment: the stack sums before fragmenting, so it is complete already
        protocol, l4 = frame[start + 9], start + (frame[start] & 0x0F) * 4
    elif ethertype == b"\x86\xdd" and len(frame) >= start + 40:
        protocol, l4 = frame[start + 6], start + 40
    else:
        return frame
    at = _CHECKSUM_AT.get(protocol)
    if at is None or len(frame) < l4 + at + 2:
        return frame
    segment = frame[l4:] + b"\0" * ((len(frame) - l4) % 2)
    total = int(np.frombuffer(segment, dtype=">u2").sum(dtype=np.uint64))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    checksum = ~total & 0xFFFF
    if protocol == 17 and checksum == 0:
        checksum = 0xFFFF  # 0 would mean "no checksum" for UDP
    return frame[:l4 + at] + struct.pack("!H", checksum) + frame[l4 + at + 2:]


def open_port(name: str, buffer_bytes: int = 32 << 20) -> socket.socket:
    """Return a non-blocking AF_PACKET raw socket bound to interface ``name``, every protocol (ETH_P_ALL).

    The buffers are forced (SO_RCVBUFFORCE, CAP_NET_ADMIN) to ``buffer_bytes``: a jumbo frame costs the kernel's
    default receive buffer (~200 KB) a third of it, and a full buffer drops frames before the switch sees them.
    """
    port = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    try:
        port.setsockopt(_SOL_PACKET, _PACKET_IGNORE_OUTGOING, 1)
    except OSError:  # an older kernel: the pkttype check in ImpairSwitch.receive does it
        pass
    for force, plain in ((33, socket.SO_RCVBUF), (32, socket.SO_SNDBUF)):  # SO_RCVBUFFORCE, SO_SNDBUFFORCE
        try:
            port.setsockopt(socket.SOL_SOCKET, force, buffer_bytes)
        except OSError:
            port.setsockopt(socket.SOL_SOCKET, plain, buffer_bytes)
    port.setsockopt(_SOL_PACKET, _PACKET_AUXDATA, 1)  # says which frames still need their checksum
    port.bind((name, ETH_P_ALL))
    port.setblocking(False)
    return port


def kernel_drops(port: socket.socket) -> int:
    """Return the frames the kernel dropped on ``port`` since the last call (PACKET_STATISTICS resets on reading)."""
    _, drops = struct.unpack("II", port.getsockopt(_SOL_PACKET, _PACKET_STATISTICS, 8))
    return drops


def serve(switch: ImpairSwitch, stopped: Callable[[], bool], clock: Callable[[], float] = time.monotonic,
          batch: int = 64) -> None:
    """Run ``switch`` on its (non-blocking) sockets until ``stopped()``: read what is readable, send what is due.

    Reads at most ``batch`` frames a port a turn, so one busy port cannot hold back the due frames of the others.
    """
    poller = select.poll()
    ancillary = socket.CMSG_SPACE(_AUXDATA.size)
    by_fd = {}
    for index, port in enumerate(switch.ports):
        poller.register(port.fileno(), select.POLLIN)
        by_fd[port.fileno()] = index
    while not stopped():
        wait = switch.timeout(clock())
        wait = _IDLE_S if wait is None else min(wait, _IDLE_S)
        try:
            ready = poller.poll(math.ceil(wait * 1e3))
        except InterruptedError:
            ready = []
        for fd, _ in ready:
            index, port = by_fd[fd], switch.ports[by_fd[fd]]
            for _ in range(batch):
                try:
                    frame, auxiliary, _, address = port.recvmsg(MAX_FRAME, ancillary)
                except BlockingIOError:
                    break
                except OSError:  # ENETDOWN when the port went down; the socket works again once it is up
                    switch.port_counts[index].receive_errors += 1
                    break
                if any(level == _SOL_PACKET and kind == _PACKET_AUXDATA and
                       _AUXDATA.unpack_from(data)[0] & _TP_STATUS_CSUMNOTREADY for level, kind, data in auxiliary):
                    frame = complete_checksum(frame)
                    switch.port_counts[index].checksums_completed += 1
                switch.receive(index, frame, address[2], clock())
        switch.send_due(clock())


def main(argv: list[str] | None = None) -> int:
    """``python -m cnn_fct_lab.impair_switch``: switch between ``--ports`` until SIGTERM, then write the counts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ports", required=True, help="comma-separated interface names, 2 or more")
    parser.add_argument("--loss", type=float, default=0.0, help="probability a frame is dropped, in [0, 1)")
    parser.add_argument("--delay-ms", type=float, default=0.0)
    parser.add_argument("--jitter-ms", type=float, default=0.0)
    parser.add_argument("--jitter", choices=JITTERS, default="uniform")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--counts", type=Path, help="where to write the counts (JSON) when stopped")
    args = parser.parse_args(argv)
    names = [name for name in args.ports.split(",") if name]
    try:
        impairment = Impairment(args.loss, args.delay_ms / 1e3, args.jitter_ms / 1e3, args.jitter, args.seed)
        ports = []
        for name in names:
            try:
                ports.append(open_port(name))
            except OSError as error:
                raise ValueError(f"--ports: cannot open {name!r}: {error.strerror or error}") from None
        switch = ImpairSwitch(ports, impairment, np.random.default_rng(args.seed), names)
    except ValueError as error:
        print(f"impair_switch: error: {error}", file=sys.stderr)
        return 2
    stop, parent = [], os.getppid()
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    print("ready", flush=True)
    started = time.monotonic()
    # Also stops when the process that started it dies unawares (SIGKILL): a namespace whose name is removed
    # lives on while a process is in it, so an orphaned switch would keep its ports and itself running.
    serve(switch, lambda: bool(stop) or os.getppid() != parent)
    for index, port in enumerate(ports):
        switch.port_counts[index].kernel_dropped += kernel_drops(port)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    counts = switch.counts() | {"cpu_s": round(usage.ru_utime + usage.ru_stime, 3),
                                "wall_s": round(time.monotonic() - started, 3)}
    if args.counts is not None:
        args.counts.write_text(json.dumps(counts, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
