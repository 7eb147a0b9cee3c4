# SPDX-License-Identifier: Apache-2.0
"""The userspace impairing switch (loss and delay without ``sch_netem``): its logic on fake ports, then for real.

The real tests (two network namespaces through the switch) skip with the reason without CAP_NET_ADMIN.
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from cnn_fct_lab.hosts import HostNetwork, HostsConfig, HostsError, namespaces_unavailable
from cnn_fct_lab.impair_switch import PACKET_OUTGOING, Impairment, ImpairSwitch, complete_checksum, serve

UNAVAILABLE = namespaces_unavailable()
needs_namespaces = pytest.mark.skipif(bool(UNAVAILABLE), reason=f"network namespaces unavailable: {UNAVAILABLE}")
HOST = 0  # sll_pkttype PACKET_HOST: a frame the port received
MAC = [bytes([0x02, 0, 0, 0, 0, i + 1]) for i in range(3)]
BROADCAST = b"\xff" * 6


class FakePort:
    """A port that records what the switch sends out of it, or refuses to send."""

    def __init__(self, broken: bool = False) -> None:
        self.sent: list[bytes] = []
        self.broken = broken

    def send(self, frame: bytes) -> int:
        if self.broken:
            raise OSError(100, "Network is down")
        self.sent.append(frame)
        return len(frame)


def frame(destination: bytes, source: bytes, payload: bytes = b"payload") -> bytes:
    return destination + source + b"\x88\xb5" + payload  # 0x88b5: the local experimental EtherType


def switch(ports: int = 3, **impairment) -> ImpairSwitch:
    return ImpairSwitch([FakePort() for _ in range(ports)], Impairment(**impairment), np.random.default_rng(0))


def test_a_broadcast_goes_to_every_other_port_and_a_learnt_address_to_its_port_only():
    hub = switch()
    hub.receive(0, frame(BROADCAST, MAC[0], b"hello"), HOST, 0.0)
    assert [len(p.sent) for p in hub.ports] == [0, 1, 1]  # never back to the port it came from
    hub.receive(2, frame(MAC[0], MAC[2], b"answer"), HOST, 0.0)  # MAC[0] was learnt on port 0
    assert [len(p.sent) for p in hub.ports] == [1, 1, 1] and hub.ports[0].sent[0].endswith(b"answer")
    hub.receive(1, frame(MAC[2], MAC[1]), HOST, 0.0)
    assert [len(p.sent) for p in hub.ports] == [1, 1, 2]
    # A frame for a MAC learnt on its own port has arrived already: nothing is sent.
    hub.receive(0, frame(MAC[0], bytes([0x02, 0, 0, 0, 0, 9])), HOST, 0.0)
    assert [len(p.sent) for p in hub.ports] == [1, 1, 2]
    counts = hub.counts()
    assert counts["directions"]["p0->p1"]["forwarded"] == 1 and counts["directions"]["p2->p0"]["bytes"] == 20
    assert counts["ports"]["p0"]["received"] == 2


def test_copies_of_frames_the_port_sent_are_ignored_and_teach_nothing():
    hub = switch()
    hub.receive(1, frame(BROADCAST, MAC[0]), PACKET_OUTGOING, 0.0)
    assert [len(p.sent) for p in hub.ports] == [0, 0, 0] and hub.port_counts[1].outgoing_ignored == 1
    hub.receive(2, frame(MAC[0], MAC[2]), HOST, 0.0)  # MAC[0] is unknown still: flooded to 0 and 1
    assert [len(p.sent) for p in hub.ports] == [1, 1, 0] and hub.port_counts[1].received == 0


def test_the_seeded_loss_drops_exactly_the_frames_its_draws_say():
    lossy = ImpairSwitch([FakePort(), FakePort()], Impairment(loss=0.3), np.random.default_rng(7))
    for k in range(10_000):
        lossy.receive(0, frame(MAC[1], MAC[0], k.to_bytes(4, "big")), HOST, 0.0)
    kept = np.random.default_rng(7).random(10_000) >= 0.3  # one draw per copy, in order, without delay
    assert [int.from_bytes(f[-4:], "big") for f in lossy.ports[1].sent] == np.flatnonzero(kept).tolist()
    direction = lossy.directions[(0, 1)]
    assert direction.dropped == 10_000 - kept.sum() and 2800 < direction.dropped < 3200
    assert direction.forwarded == kept.sum() and direction.delayed == 0


def test_each_copy_of_a_flooded_frame_has_its_own_loss_draw():
    lossy = switch(loss=0.5)
    for _ in range(2000):
        lossy.receive(0, frame(BROADCAST, MAC[0]), HOST, 0.0)
    one, two = len(lossy.ports[1].sent), len(lossy.ports[2].sent)
    assert 900 < one < 1100 and 900 < two < 1100 and one != two


def test_a_fixed_delay_holds_every_frame_until_due_in_the_order_it_came():
    slow = switch(ports=2, delay_s=0.1)
    for k in range(5):
        slow.receive(0, frame(MAC[1], MAC[0], bytes([k])), HOST, 1.0)
    assert slow.ports[1].sent == [] and slow.held == 5 and slow.timeout(1.0) == pytest.approx(0.1)
    assert slow.send_due(1.0999) == 0
    assert slow.send_due(1.1) == 5 and [f[-1] for f in slow.ports[1].sent] == [0, 1, 2, 3, 4]
    assert slow.timeout(1.2) is None and slow.directions[(0, 1)].delayed == 5


def test_uniform_jitter_keeps_every_delay_within_its_bounds():
    jittery = switch(ports=2, delay_s=0.05, jitter_s=0.01)
    for k in range(1000):
        jittery.receive(0, frame(MAC[1], MAC[0], k.to_bytes(2, "big")), HOST, 0.0)
    assert 0.04 <= jittery.timeout(0.0) < 0.0401  # the earliest of 1000 uniform draws over [40, 60] ms
    assert jittery.send_due(0.0399) == 0
    due = jittery.send_due(0.05)
    assert 400 < due < 600  # about half are due by the middle of the range
    assert jittery.send_due(0.06) == 1000 - due and jittery.held == 0
    order = [int.from_bytes(f[-2:], "big") for f in jittery.ports[1].sent]
    assert order != sorted(order)  # jitter reorders frames, as netem's does


def test_normal_jitter_has_its_mean_and_spread_and_never_goes_below_zero():
    draws = switch(ports=2, delay_s=0.05, jitter_s=0.01, jitter="normal")
    delays = np.array([draws._delay() for _ in range(4000)])
    assert abs(delays.mean() - 0.05) < 0.001 and abs(delays.std() - 0.01) < 0.001
    clipped = switch(ports=2, delay_s=0.0, jitter_s=0.01, jitter="normal")
    delays = np.array([clipped._delay() for _ in range(1000)])
    assert delays.min() == 0.0 and 400 < (delays == 0.0).sum() < 600


def test_a_port_that_refuses_to_send_counts_its_errors_and_the_others_still_get_the_frame():
    hub = ImpairSwitch([FakePort(), FakePort(broken=True), FakePort()], Impairment(), np.random.default_rng(0))
    hub.receive(0, frame(BROADCAST, MAC[0]), HOST, 0.0)
    assert hub.directions[(0, 1)].send_errors == 1 and hub.directions[(0, 1)].forwarded == 0
    assert len(hub.ports[2].sent) == 1


@pytest.mark.parametrize("fields, name", [(dict(loss=1.0), "Impairment.loss"), (dict(loss=-0.1), "Impairment.loss"),
                                          (dict(delay_s=11.0), "Impairment.delay_s"),
                                          (dict(jitter_s=-1.0), "Impairment.jitter_s"),
                                          (dict(jitter="pareto"), "Impairment.jitter"),
                                          (dict(seed=-1), "Impairment.seed")])
def test_an_impairment_is_checked_naming_the_field(fields, name):
    with pytest.raises(ValueError, match=name):
        Impairment(**fields)


def test_a_switch_needs_two_ports():
    with pytest.raises(ValueError, match="ImpairSwitch.ports"):
        ImpairSwitch([FakePort()], Impairment(), np.random.default_rng(0))


def _ones_complement(data: bytes) -> int:
    data += b"\0" * (len(data) % 2)
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def _udp_frame(payload: bytes, partial: bool, flags_fragment: int = 0) -> bytes:
    source, destination = bytes([10, 213, 0, 1]), bytes([10, 213, 0, 2])
    length = 8 + len(payload)
    pseudo = _ones_complement(source + destination + struct.pack("!BBH", 0, 17, length))
    udp = struct.pack("!HHHH", 5000, 6000, length, 0) + payload
    full = ~_ones_complement(source + destination + struct.pack("!BBH", 0, 17, length) + udp) & 0xFFFF
    udp = udp[:6] + struct.pack("!H", pseudo if partial else full) + udp[8:]
    ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + length, 1, flags_fragment, 64, 17, 0, source, destination)
    return MAC[1] + MAC[0] + b"\x08\x00" + ip + udp


@pytest.mark.parametrize("payload", [b"", b"odd", b"x" * 1000, bytes(range(256)) * 255])
def test_a_partial_udp_checksum_is_completed_to_the_one_the_sender_would_have_sent(payload):
    complete = _udp_frame(payload, partial=False)
    assert complete_checksum(_udp_frame(payload, partial=True)) == complete
    assert complete_checksum(complete) != complete or _ones_complement(complete[34:]) == 0xFFFF


def test_fragments_and_frames_that_are_not_ip_are_left_as_they_are():
    fragment = _udp_frame(b"abc", partial=True, flags_fragment=0x2000)  # more fragments
    arp = MAC[1] + MAC[0] + b"\x08\x06" + bytes(28)
    assert complete_checksum(fragment) == fragment and complete_checksum(arp) == arp


class UnixPort:
    """One end of a datagram socketpair as a port: the first byte of each datagram is its sll_pkttype."""

    def __init__(self, end: socket.socket) -> None:
        self.end = end
        end.setblocking(False)

    def fileno(self) -> int:
        return self.end.fileno()

    def send(self, data: bytes) -> int:
        return self.end.send(bytes([HOST]) + data)

    def recvmsg(self, size: int, ancillary: int):
        data = self.end.recv(size)
        return data[1:], [], 0, ("port", 3, data[0], 1, b"")


def test_the_serving_loop_forwards_after_the_delay_and_stops_when_told():
    pairs = [socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM) for _ in range(2)]
    hub = ImpairSwitch([UnixPort(switch_end) for switch_end, _ in pairs], Impairment(delay_s=0.1),
                       np.random.default_rng(0))
    stop = threading.Event()
    loop = threading.Thread(target=serve, args=(hub, stop.is_set))
    loop.start()
    try:
        host0, host1 = pairs[0][1], pairs[1][1]
        host1.settimeout(2.0)
        host0.send(bytes([PACKET_OUTGOING]) + frame(BROADCAST, MAC[0], b"copy"))
        sent = time.monotonic()
        host0.send(bytes([HOST]) + frame(BROADCAST, MAC[0], b"real"))
        arrived = host1.recv(100)
        waited = time.monotonic() - sent
    finally:
        stop.set()
        loop.join(5)
    assert arrived[1:].endswith(b"real") and 0.1 <= waited < 1.0 and not loop.is_alive()
    assert hub.port_counts[0].outgoing_ignored == 1 and hub.directions[(0, 1)].forwarded == 1
    for pair in pairs:
        for end in pair:
            end.close()


def _root_links() -> list[str]:
    listed = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True).stdout
    return sorted(line.split(":")[1].strip() for line in listed.splitlines())


_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('0.0.0.0', 5000))
s.settimeout(40)  # the client's first ping may take its 20 tries (ARP and pings lost at loss 0.5): not 8 s
count = 0
try:
    while True:
        data, peer = s.recvfrom(70000)
        s.settimeout(8)  # once the client is through, 8 s of silence means it is done
        if data.startswith(b'ping'):
            s.sendto(data, peer)
        count += data == b'data'
        if data == b'done':
            break
except socket.timeout:
    pass
print(count)
"""

_CLIENT = """
import socket, sys, time
server, burst = sys.argv[1], int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.settimeout(1.5)
for attempt in range(20):  # until ARP is resolved and one ping came back (each way may be lost)
    s.sendto(b'ping', (server, 5000))
    try:
        s.recvfrom(100); break
    except socket.timeout:
        pass
rtts = []
for k in range(3):
    sent = time.monotonic(); s.sendto(b'ping' + b'x' * 60000, (server, 5000))
    try:
        s.recvfrom(70000); rtts.append(time.monotonic() - sent)
    except socket.timeout:
        pass
for k in range(burst):
    s.sendto(b'data', (server, 5000)); time.sleep(0.0005)
for k in range(20):  # one of them ends the echo (it waits 8 s for more otherwise)
    s.sendto(b'done', (server, 5000)); time.sleep(0.01)
print(' '.join(f'{r:.4f}' for r in rtts))
"""


def _static_neighbours(network: HostNetwork) -> None:
    """Give each host a permanent ARP entry for the other, so that no address resolution crosses the switch."""
    import json

    def mac(host: str) -> str:
        shown = subprocess.run(["ip", "-n", network.namespace(host), "-j", "link", "show", "eth0"],
                               capture_output=True, text=True, check=True).stdout
        return json.loads(shown)[0]["address"]

    for host, other in (("a", "b"), ("b", "a")):
        subprocess.run(["ip", "-n", network.namespace(host), "neigh", "replace", network.address(other), "lladdr",
                        mac(other), "dev", "eth0", "nud", "permanent"], check=True)


def _exchange(network: HostNetwork, burst: int) -> tuple[list[float], int]:
    """Ping-pong a 60 KB datagram from host a to b three times, then send ``burst`` datagrams.

    Returns the round trips (s) and how many of the ``burst`` datagrams host b received.
    """
    env = dict(os.environ, PYTHONPATH="")
    echo = subprocess.Popen([*network.exec_prefix("b"), sys.executable, "-c", _ECHO], stdout=subprocess.PIPE,
                            text=True, env=env)
    time.sleep(0.5)
    client = subprocess.run([*network.exec_prefix("a"), sys.executable, "-c", _CLIENT, network.address("b"),
                             str(burst)], capture_output=True, text=True, timeout=60, env=env)
    received = int(echo.communicate(timeout=30)[0].strip())
    assert client.returncode == 0, client.stderr
    return [float(r) for r in client.stdout.split()], received


@needs_namespaces
def test_two_hosts_through_the_userspace_switch_see_its_delay_on_a_round_trip():
    before = _root_links()
    network = HostNetwork(HostsConfig(("a", "b"), userspace_switch=Impairment(delay_s=0.1)))
    with network:
        rtts, _ = _exchange(network, burst=0)
        mtu = subprocess.run([*network.exec_prefix("a"), "cat", "/sys/class/net/eth0/mtu"], capture_output=True,
                             text=True).stdout.strip()
        assert _root_links() == before
    assert mtu == "65535" and len(rtts) == 3, rtts
    assert all(0.2 <= rtt < 0.4 for rtt in rtts), rtts  # 100 ms each way, the 60 KB datagram one frame
    counts = network.switch_counts
    assert counts["exit_code"] == 0 and counts["directions"]["p0->p1"]["delayed"] >= 4
    assert counts["ports"]["p0"]["checksums_completed"] > 0  # the hosts' stacks left them to the "device"
    assert _root_links() == before and not any(name.startswith(network._base) for name in _namespaces())


@needs_namespaces
def test_half_of_the_datagrams_are_lost_through_a_switch_with_loss_one_half():
    network = HostNetwork(HostsConfig(("a", "b"))).up()  # a kernel bridge first, as graph runs make it
    try:
        network.impair(Impairment(loss=0.5, seed=3))
        _static_neighbours(network)  # this counts datagrams: ARP at loss 0.5 could stall the handshake for good
        _, received = _exchange(network, burst=1000)
    finally:
        network.down()
    counts = network.switch_counts["directions"]["p0->p1"]
    assert 400 < received < 600, received  # binomial(1000, 0.5): 500 ± 16
    assert 0.4 < counts["dropped"] / (counts["dropped"] + counts["forwarded"]) < 0.6, counts
    assert network.switch_counts["ports"]["p0"]["kernel_dropped"] == 0


@needs_namespaces
def test_a_switch_that_cannot_start_is_an_error_and_the_network_is_removed(monkeypatch):
    monkeypatch.setattr(Impairment, "arguments", lambda self: ["--loss", "2"])
    network = HostNetwork(HostsConfig(("a", "b"), userspace_switch=Impairment()))
    with pytest.raises(HostsError, match="the userspace switch did not start: .*Impairment.loss"):
        network.up()
    assert not any(name.startswith(network._base) for name in _namespaces())


def _namespaces() -> list[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in listed.splitlines() if line.strip()]
