# SPDX-License-Identifier: Apache-2.0
"""Several hosts on one machine: Linux network namespaces joined by a bridge that exists only inside them.

Each host is a network namespace with its own ``lo`` and one interface ``eth0`` (a private address of
``HostsConfig.subnet``, a ``224.0.0.0/4`` route for DDS multicast discovery). The ``eth0`` of every host is
one end of a veth pair whose other end is a port of a bridge in a further namespace, the switch. Nothing is
created in the machine's own namespace: no interface, no address, no route there, so DDS traffic between the
hosts cannot leave the machine. Needs CAP_NET_ADMIN (root) and the ``ip`` tool of iproute2
(:func:`namespaces_unavailable` says why not).

With ``HostsConfig.userspace_switch`` the ports are not on a kernel bridge: an impairing switch in userspace
(:mod:`cnn_fct_lab.impair_switch`, a process in the switch namespace) forwards between them, dropping and
delaying frames, for kernels without ``sch_netem``; the links then get a jumbo MTU (``HostsConfig.mtu``) so that
a 64 KB DDS fragment is one Ethernet frame, not 45.

Namespaces are named ``cfh-<pid>-<token>-<host>`` (``<pid>`` of the process that made them): they are removed
on :meth:`HostNetwork.down`, at interpreter exit (``atexit``), and by the next :func:`remove_stale` once their
process has died (a SIGKILL skips both others).
"""

from __future__ import annotations

import atexit
import json
import os
import re
import secrets
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cnn_fct_tracker.graph_processes import PIPELINE_NODES

from .impair_switch import Impairment

#: First part of the name of every namespace this module makes (how :func:`remove_stale` knows its own).
PREFIX = "cfh"
#: The switch namespace's suffix: a host name cannot end with it (host names have no ``-``).
SWITCH = "-switch"
#: Most hosts one run may make.
MAX_HOSTS = 32
#: The links' MTU with the userspace switch: veth's largest, so a UDP datagram of up to 65507 bytes (a DDS
#: fragment is at most 64 KB) is one IP packet, one Ethernet frame, not 45 at 1500 (Python forwards ~10^4 frames/s).
JUMBO_MTU = 65535
#: How long the userspace switch may take to start (a Python interpreter importing numpy on a loaded machine).
SWITCH_START_S = 20.0
_TOOLS = Path(__file__).resolve().parent.parent  # where cnn_fct_lab is, for the switch process
_HOST_NAME = re.compile(r"[a-z][a-z0-9_]{0,15}")
_PRIVATE_SUBNET = re.compile(r"(10\.\d{1,3}|192\.168|172\.(1[6-9]|2\d|3[01]))\.\d{1,3}")
_OWN = re.compile(rf"{PREFIX}-(\d+)-[0-9a-f]+-")


class HostsError(ValueError):
    """The hosts could not be made (no permission, no ``ip`` tool) or a command on them failed; the text says why."""


@dataclass(frozen=True)
class HostsConfig:
    """Which hosts, on which private subnet.

    Attributes
    ----------
    names : host names, 1..:data:`MAX_HOSTS` distinct, each ``[a-z][a-z0-9_]{0,15}``
    subnet : first three octets of a private /24 (10.x.y, 172.16-31.y, 192.168.y); host i gets ``.{i + 1}``.
        It exists only inside the namespaces, so it cannot clash with the machine's own networks.
    userspace_switch : None: the ports are joined by a kernel bridge; an :class:`Impairment` (``Impairment()``
        for none): by the userspace impairing switch, which applies it to every frame between two hosts
    mtu : the links' MTU (both ends of every veth pair), in [1280, 65535]; 0: 1500 on the kernel bridge,
        :data:`JUMBO_MTU` with the userspace switch
    """

    names: tuple[str, ...]
    subnet: str = "10.213.0"
    userspace_switch: Impairment | None = None
    mtu: int = 0

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        if not 1 <= len(names) <= MAX_HOSTS:
            raise ValueError(f"HostsConfig.names: give 1 to {MAX_HOSTS} host names, got {len(names)}")
        for name in names:
            if not isinstance(name, str) or not _HOST_NAME.fullmatch(name):
                raise ValueError(f"HostsConfig.names: {name!r} is not a host name (a lower-case letter, then up to "
                                 "15 lower-case letters, digits or _)")
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise ValueError(f"HostsConfig.names: {', '.join(repeated)} given more than once")
        if not _PRIVATE_SUBNET.fullmatch(self.subnet) or any(int(o) > 255 for o in self.subnet.split(".")):
            raise ValueError(f"HostsConfig.subnet must be the first three octets of a private /24 (e.g. 10.213.0), "
                             f"got {self.subnet!r}")
        if self.userspace_switch is not None and not isinstance(self.userspace_switch, Impairment):
            raise ValueError(f"HostsConfig.userspace_switch must be None or an Impairment, got "
                             f"{type(self.userspace_switch).__name__}")
        if not isinstance(self.mtu, int) or not (self.mtu == 0 or 1280 <= self.mtu <= JUMBO_MTU):
            raise ValueError(f"HostsConfig.mtu must be 0 (the default) or in [1280, {JUMBO_MTU}], got {self.mtu!r}")

    @property
    def link_mtu(self) -> int:
        """The MTU the links get: ``mtu``, or its default for the kind of switch."""
        return self.mtu or (1500 if self.userspace_switch is None else JUMBO_MTU)


@dataclass(frozen=True)
class LinkBytes:
    """Byte counters of one host's link, read on the switch's side of its veth pair.

    Attributes
    ----------
    sent : bytes the host sent into the link
    received : bytes the link delivered to the host
    """

    sent: int
    received: int


def _run(command: list[str], check: bool = True) -> subprocess.CompletedProcess:
    """Run ``command`` (``ip``, ``tc``); a failure raises :class:`HostsError` with the tool's own message."""
    done = subprocess.run(command, capture_output=True, text=True)
    if check and done.returncode != 0:
        raise HostsError(f"{' '.join(command)} failed: {done.stderr.strip() or f'exit {done.returncode}'}")
    return done


def _ip(*arguments: str, check: bool = True) -> subprocess.CompletedProcess:
    return _run(["ip", *arguments], check)


def _ns_exec(namespace: str) -> list[str]:
    return ["ip", "netns", "exec", namespace]


def _has_net_admin() -> bool:
    try:
        with open("/proc/self/status") as status:
            effective = next(line.split()[1] for line in status if line.startswith("CapEff:"))
    except (OSError, StopIteration, IndexError):
        return os.geteuid() == 0
    return bool(int(effective, 16) & (1 << 12))  # CAP_NET_ADMIN is capability 12


def namespaces_unavailable() -> str:
    """Return why network-namespace hosts cannot be made here, or ``''`` when they can.

    Checks the ``ip`` tool, CAP_NET_ADMIN, and that a namespace can really be added and removed
    (a container may hold the capability yet forbid mounting ``/run/netns``).
    """
    if shutil.which("ip") is None:
        return "the ip tool of iproute2 is not installed"
    if not _has_net_admin():
        return "network namespaces need CAP_NET_ADMIN (root); this process does not have it"
    probe = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}-probe"
    added = _ip("netns", "add", probe, check=False)
    if added.returncode != 0:
        return f"ip netns add failed: {added.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return ""


def netem_unavailable() -> str:
    """Return why ``tc netem`` (loss, delay) cannot be applied to the hosts' links here, or ``''`` when it can.

    Asked of the kernel on a namespace's ``lo``: a kernel without ``sch_netem`` answers "Specified qdisc
    kind is unknown".
    """
    reason = namespaces_unavailable()
    if reason or shutil.which("tc") is None:
        return reason or "the tc tool of iproute2 is not installed"
    probe = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}-probe"
    _ip("netns", "add", probe)
    try:
        done = _run(["tc", "-n", probe, "qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"], check=False)
    finally:
        _ip("netns", "del", probe, check=False)
    return "" if done.returncode == 0 else f"tc netem is refused by this kernel: {done.stderr.strip()}"


def _namespaces() -> list[str]:
    listed = _ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in listed.splitlines() if line.strip()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Remove the namespaces of this module whose process has died (a run killed before it could clean up).

    Returns
    -------
    The names removed; namespaces of live processes (concurrent runs) are left alone.
    """
    stale = [name for name in _namespaces()
             if (match := _OWN.match(name)) and int(match.group(1)) != os.getpid() and not _alive(int(match.group(1)))]
    for name in stale:
        _ip("netns", "del", name, check=False)
    return stale


class HostNetwork:
    """The namespaces of one run and the bridge between them; a context manager that removes them on exit.

    Parameters
    ----------
    config : the hosts and their subnet
    """

    def __init__(self, config: HostsConfig) -> None:
        self.config = config
        self._base = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}"
        self._made: list[str] = []
        self._switch_process: subprocess.Popen | None = None
        self._bridged = True
        self._counts_dir: Path | None = None
        #: What the userspace switch did (:meth:`ImpairSwitch.counts`, its CPU and wall seconds), once stopped.
        self.switch_counts: dict = {}

    @property
    def switch(self) -> str:
        """Name of the switch namespace (the bridge ``br0`` or the userspace switch, one port ``p<i>`` per host)."""
        return self._base + SWITCH

    def namespace(self, host: str) -> str:
        """Return the network namespace of ``host`` (for ``ip netns exec``)."""
        if host not in self.config.names:
            raise HostsError(f"no host {host!r} (hosts: {', '.join(self.config.names)})")
        return f"{self._base}-{host}"

    def address(self, host: str) -> str:
        """Return the IPv4 address of ``host`` on its ``eth0``."""
        return f"{self.config.subnet}.{self.config.names.index(host) + 1}"

    def exec_prefix(self, host: str) -> list[str]:
        """Return the command prefix that runs a program on ``host``."""
        return _ns_exec(self.namespace(host))

    @staticmethod
    def environment(env: dict[str, str]) -> dict[str, str]:
        """Return ``env`` for a ROS 2 process on a host: discovery on the host's subnet, UDP only.

        ``SUBNET`` (not ``LOCALHOST``) because the peers are other hosts; safe, as the subnet exists only
        inside the namespaces. UDPv4 only: Fast DDS would otherwise carry data between processes it takes
        to be on one machine through shared memory (``/dev/shm`` is shared), bypassing the links. Options given
        for it are kept (``UDPv4?sockets_size=4194304``: Fast DDS's socket buffers; the namespaces' kernel
        defaults, 208 KB, are read-only there, inherited from the machine's).
        """
        env = dict(env)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        transports = env.get("FASTDDS_BUILTIN_TRANSPORTS", "")
        env["FASTDDS_BUILTIN_TRANSPORTS"] = transports if transports.startswith("UDPv4?") else "UDPv4"
        env.pop("ROS_STATIC_PEERS", None)
        return env

    def up(self) -> "HostNetwork":
        """Make the switch and the hosts (removing stale namespaces of dead runs first).

        Raises
        ------
        HostsError
            Naming what could not be made; whatever was made is removed again.
        """
        reason = namespaces_unavailable()
        if reason:
            raise HostsError(f"cannot make the hosts {', '.join(self.config.names)}: {reason}")
        remove_stale()
        atexit.register(self.down)
        try:
            self._add(self.switch)
            bridged = self._bridged = self.config.userspace_switch is None
            if bridged:
                _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
                # No snooping: the bridge then floods multicast (DDS discovery) to every port without an IGMP querier.
                _ip("-n", self.switch, "link", "set", "br0", "type", "bridge", "mcast_snooping", "0")
                _ip("-n", self.switch, "link", "set", "br0", "up")
            for index, host in enumerate(self.config.names):
                namespace = self.namespace(host)
                self._add(namespace)
                port = f"p{index}"
                # Both ends are made inside the namespaces: no name is ever taken in the machine's own.
                _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", namespace)
                _ip("-n", self.switch, "link", "set", port, *(("master", "br0") if bridged else ()), "up")
                self._set_mtu(host, self.config.link_mtu)
                _ip("-n", namespace, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
                _ip("-n", namespace, "link", "set", "eth0", "up")
                _ip("-n", namespace, "link", "set", "lo", "up")
                _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", "eth0")
            if not bridged:
                self._start_switch(self.config.userspace_switch)
        except BaseException:
            self.down()
            raise
        return self

    def _add(self, namespace: str) -> None:
        _ip("netns", "add", namespace)
        self._made.append(namespace)

    def _set_mtu(self, host: str, mtu: int) -> None:
        if mtu != 1500:  # 1500 is what a new veth pair has
            _ip("-n", self.switch, "link", "set", self._port(host), "mtu", str(mtu))
            _ip("-n", self.namespace(host), "link", "set", "eth0", "mtu", str(mtu))

    def impair(self, impairment: Impairment, mtu: int = JUMBO_MTU) -> None:
        """Put the userspace switch between the hosts with ``impairment``, in place of the bridge or a running switch.

        For a network made with the kernel bridge (as ``graph.run_graphs`` makes it): its ports leave ``br0``
        and every link gets ``mtu``. Call it before the hosts' processes start (an MTU change under a running
        DDS participant is not what a real network does).

        Raises
        ------
        HostsError
            When the switch does not start (its own error), or when the network is not up.
        """
        if not self._made:
            raise HostsError("impair: the network is not up")
        self.stop_switch()
        for host in self.config.names:
            if self._bridged:
                _ip("-n", self.switch, "link", "set", self._port(host), "nomaster")
            self._set_mtu(host, mtu)
        self._bridged = False
        self._start_switch(impairment)

    def _start_switch(self, impairment: Impairment) -> None:
        self._counts_dir = self._counts_dir or Path(tempfile.mkdtemp(prefix="cnn-fct-switch-"))
        ports = ",".join(self._port(host) for host in self.config.names)
        command = [*_ns_exec(self.switch), sys.executable, "-m", "cnn_fct_lab.impair_switch", "--ports", ports,
                   *impairment.arguments(), "--counts", str(self._counts_dir / "counts.json")]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(_TOOLS), os.environ.get("PYTHONPATH")])))
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        self._switch_process = process
        deadline = time.monotonic() + SWITCH_START_S
        while time.monotonic() < deadline and process.poll() is None:
            if select.select([process.stdout], [], [], 0.1)[0]:
                if process.stdout.readline().strip() == b"ready":
                    return
        error = (process.stderr.read().decode(errors="replace").strip()[-400:] if process.poll() is not None
                 else f"not ready within {SWITCH_START_S:g} s")
        self.stop_switch()
        raise HostsError(f"the userspace switch did not start: {error or f'exit {process.returncode}'}")

    def stop_switch(self) -> dict:
        """Stop the userspace switch (SIGTERM) and return what it did (also kept in :attr:`switch_counts`).

        Returns ``{}`` when none runs. The counts of several switches of one network (:meth:`impair` again)
        are those of the last.
        """
        process, self._switch_process = self._switch_process, None
        if process is None:
            return {}
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for stream in (process.stdout, process.stderr):
            stream.close()
        counts_file = self._counts_dir / "counts.json"
        if counts_file.is_file():
            self.switch_counts = json.loads(counts_file.read_text()) | {"exit_code": process.returncode}
            counts_file.unlink()
        return self.switch_counts

    def down(self) -> None:
        """Remove every namespace of this run (their veth pairs and the bridge go with them); safe to repeat.

        The userspace switch, if any, is stopped first (its counts in :attr:`switch_counts`).
        """
        try:
            self.stop_switch()
        finally:
            if self._counts_dir is not None:
                shutil.rmtree(self._counts_dir, ignore_errors=True)
                self._counts_dir = None
        while self._made:
            _ip("netns", "del", self._made.pop(), check=False)
        atexit.unregister(self.down)

    def _port(self, host: str) -> str:
        self.namespace(host)  # an unknown host is an error naming the hosts
        return f"p{self.config.names.index(host)}"

    def set_link(self, host: str, up: bool) -> None:
        """Take the link of ``host`` down or bring it up again (its switch port: ``eth0`` loses its carrier only).

        The switch's side, not ``eth0``: an interface taken down loses its routes (the multicast one too),
        one whose peer goes down keeps them, as a host whose cable is pulled does.
        """
        _ip("-n", self.switch, "link", "set", self._port(host), "up" if up else "down")

    def netem(self, host: str, arguments: Sequence[str]) -> None:
        """Apply ``tc ... netem ARGUMENTS`` (e.g. ``loss 5%``) to both directions of the link of ``host``.

        Raises
        ------
        HostsError
            With tc's message, e.g. when the kernel has no ``sch_netem`` (:func:`netem_unavailable` says so first).
        """
        for namespace, device in ((self.switch, self._port(host)), (self.namespace(host), "eth0")):
            _run(["tc", "-n", namespace, "qdisc", "replace", "dev", device, "root", "netem", *arguments])

    def link_bytes(self) -> dict[str, LinkBytes]:
        """Return each host's link byte counters (``ip -s link`` on the switch side), keyed by host name."""
        ports = json.loads(_ip("-n", self.switch, "-s", "-j", "link", "show").stdout)
        stats = {port["ifname"]: port["stats64"] for port in ports if "stats64" in port}
        # The switch's port receives what the host sends and transmits what the host receives.
        return {host: LinkBytes(sent=int(stats[f"p{i}"]["rx"]["bytes"]), received=int(stats[f"p{i}"]["tx"]["bytes"]))
                for i, host in enumerate(self.config.names)}

    def __enter__(self) -> "HostNetwork":
        return self.up()

    def __exit__(self, *exc) -> None:
        self.down()


#: Roles of hosts and the executables each runs (``cnn-fct-lab graph --hosts camera,compute,consumer``).
ROLES = {"camera": ("bag_player", "segmentation_node", "detection_node"), "compute": ("tracker_node",),
         "consumer": ("track_recorder",)}


def place_nodes(hosts: Sequence[str]) -> dict[str, str]:
    """Return the host of every executable for the given host names, in role order (camera, compute, consumer).

    One host runs everything; two: the first is the camera host, the second runs the tracker and the
    recorder; three: one role each. ``pipeline_process`` is placed only where the three stages share a host.

    Raises
    ------
    HostsError
        No host, more than three, or a name given twice.
    """
    hosts = list(hosts)
    if not 1 <= len(hosts) <= len(ROLES) or len(set(hosts)) != len(hosts):
        raise HostsError(f"--hosts takes 1 to {len(ROLES)} distinct names (the {', '.join(ROLES)} hosts, in "
                         f"that order), got {','.join(hosts) or 'none'}")
    role_host = {role: hosts[min(index, len(hosts) - 1)] for index, role in enumerate(ROLES)}
    placement = {executable: role_host[role] for role, executables in ROLES.items() for executable in executables}
    stage_hosts = {placement[name] for name in PIPELINE_NODES}
    if len(stage_hosts) == 1:  # the three stages on one host: so is their one process, when the graph runs one
        placement["pipeline_process"] = stage_hosts.pop()
    return placement


class HostDeployment:
    """A graph run across hosts: the :class:`cnn_fct_tracker.graph.Deployment` of network namespaces.

    Parameters
    ----------
    hosts : host names, in role order (:func:`place_nodes`); checked here, before anything is made
    network_hook : called as ``hook(network, None)`` once the network is up (before any process starts), then
        ``hook(network, frames_answered)`` about five times a second while the graph runs: where faults are
        injected (:mod:`cnn_fct_lab.net_faults`)
    """

    def __init__(self, hosts: Sequence[str], network_hook=None) -> None:
        self.hosts = tuple(hosts)
        self.placement = place_nodes(self.hosts)  # a bad --hosts fails before anything is made
        HostsConfig(self.hosts)
        self.network_hook = network_hook
        self.network: HostNetwork | None = None
        self._before: dict[str, LinkBytes] = {}

    def up(self, env: dict[str, str]):
        """Make the hosts; return where each executable runs (a ``Placement``)."""
        from cnn_fct_tracker.graph import Placement

        self.network = HostNetwork(HostsConfig(self.hosts)).up()
        environment = self.network.environment(env)
        if self.network_hook is not None:
            self.network_hook(self.network, None)
        self._before = self.network.link_bytes()
        prefixes = {name: tuple(self.network.exec_prefix(host)) for name, host in self.placement.items()}
        return Placement(prefixes=prefixes,
                         environments={name: environment for name in self.placement})

    def tick(self, answered: int) -> None:
        """Let the network hook inject its faults."""
        if self.network is not None and self.network_hook is not None:
            self.network_hook(self.network, answered)

    def traffic(self) -> dict[str, LinkBytes]:
        """Return the bytes each host's link carried since ``up``."""
        after = self.network.link_bytes()
        return {host: LinkBytes(after[host].sent - self._before[host].sent,
                                after[host].received - self._before[host].received) for host in after}

    def down(self) -> None:
        """Remove the hosts."""
        if self.network is not None:
            self.network.down()
            self.network = None
