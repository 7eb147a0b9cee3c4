# SPDX-License-Identifier: Apache-2.0
"""DDS for the processes a command starts: confined to loopback, on a ROS domain of their own, peers enough.

Every node graph ``cnn-fct`` starts (``graph``, ``demo``, the lab's runs) gets its environment from
:func:`ros_environment`: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain no other run on the machine
holds (:func:`reserve_domain`), so concurrent runs never cross-talk and nothing leaves the machine.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path


class DomainError(ValueError):
    """No ROS domain is free for a run (every one of :data:`DOMAINS` is held by another run)."""


#: Domains a ``cnn-fct`` run picks from (all valid on Linux with Fast DDS's default ports).
DOMAINS = range(1, 102)
#: The highest ROS_DOMAIN_ID a user may ask for.
MAX_DOMAIN_ID = 232
_HELD_DOMAINS: list[int] = []  # lock-file descriptors, held until this process exits


def reserve_domain(lock_dir: Path | None = None) -> int:
    """Pick a random ROS domain no other ``cnn-fct`` run on this machine holds, and hold it while this process lives.

    Each domain has a lock file in the temporary folder (an advisory ``flock``, released by the kernel when
    the process ends, however it ends), so two concurrent runs never share a domain and cross-talk.

    Raises
    ------
    DomainError
        Every domain of :data:`DOMAINS` is held.
    """
    import fcntl

    folder = Path(lock_dir or tempfile.gettempdir())
    candidates = list(DOMAINS)
    random.SystemRandom().shuffle(candidates)
    for domain in candidates:
        try:  # O_NOFOLLOW: a planted symlink is skipped, never followed
            descriptor = os.open(folder / f"cnn_fct_tracker.ros_domain.{domain}.lock",
                                 os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o600)
        except OSError:
            continue
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(descriptor)
            continue
        _HELD_DOMAINS.append(descriptor)
        return domain
    raise DomainError(f"every ROS domain {DOMAINS.start}-{DOMAINS.stop - 1} is held by another cnn-fct run")


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """Return this process's environment with DDS confined to loopback, on a ROS domain of its own.

    The domain is ``domain_id`` if given, else ``ROS_DOMAIN_ID`` if the user set it, else a free one
    (:func:`reserve_domain`): two runs on one machine then never see each other's nodes.

    Raises
    ------
    ValueError
        ``domain_id`` (or ``ROS_DOMAIN_ID``) is not an integer in 0..232.
    """
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is None and env.get("ROS_DOMAIN_ID", "").strip():
        given, source = env["ROS_DOMAIN_ID"].strip(), "ROS_DOMAIN_ID"
    else:
        given, source = (domain_id if domain_id is not None else reserve_domain()), "--domain-id"
    try:
        domain = int(given)
    except ValueError:
        domain = -1
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ValueError(f"{source} must be an integer in 0..{MAX_DOMAIN_ID}, got {given!r}")
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update(large_data_environment(env))
    return env


#: Fast DDS's own transports with an 8 MB shared-memory segment instead of 512 KB (the file says why).
LARGE_DATA_PROFILE = Path(__file__).resolve().with_name("dds_profiles") / "large_images.xml"
#: Where Fast DDS 2 (Jazzy) and Fast DDS 3 read the path of their default XML profile.
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: ``CNN_FCT_DDS_PROFILE=off`` keeps Fast DDS's defaults in every process this package starts or runs.
PROFILE_SWITCH = "CNN_FCT_DDS_PROFILE"
#: The profile Fast DDS reads from the working folder when neither variable is set.
WORKING_FOLDER_PROFILES = ("DEFAULT_FASTRTPS_PROFILES.xml", "DEFAULT_FASTDDS_PROFILES.xml")


def profile_variables(path: Path | str) -> dict[str, str]:
    """Return both :data:`PROFILE_VARIABLES` set to ``path`` (Fast DDS 2 reads one, Fast DDS 3 the other)."""
    return {name: str(path) for name in PROFILE_VARIABLES}


def large_data_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """Return the variables that give Fast DDS :data:`LARGE_DATA_PROFILE`, or nothing when the user chose otherwise.

    Nothing when either of :data:`PROFILE_VARIABLES` is set (the user's profile), the working folder holds a
    profile Fast DDS would read itself, ``RMW_IMPLEMENTATION`` is another middleware, or
    :data:`PROFILE_SWITCH` is ``off``. Images bigger than Fast DDS's default 512 KB segment otherwise go as UDP
    fragments: a 640 x 480 bgr8 image took 14 ms from publisher to subscriber here, 4 ms with this profile.
    """
    env = os.environ if env is None else env
    rmw = env.get("RMW_IMPLEMENTATION", "").strip()
    if (env.get(PROFILE_SWITCH, "").strip().lower() in ("off", "0", "false") or rmw not in ("", "rmw_fastrtps_cpp")
            or any(env.get(name, "").strip() for name in PROFILE_VARIABLES)
            or any(Path(name).is_file() for name in WORKING_FOLDER_PROFILES) or not LARGE_DATA_PROFILE.is_file()):
        return {}
    return profile_variables(LARGE_DATA_PROFILE)


def use_large_data_profile() -> None:
    """Give this process's Fast DDS participants :data:`LARGE_DATA_PROFILE` (before ``rclpy.init``), if wanted."""
    os.environ.update(large_data_environment())


#: Participants rmw_fastrtps announces itself to on 127.0.0.1 under LOCALHOST discovery (its UDP transport's
#: ``maxInitialPeersRange``): past this many processes on one machine some never find each other.
LOCALHOST_PEERS = 32


def loopback_peers_profile(path: Path, peers: int) -> Path:
    """Write a Fast DDS XML profile letting each participant announce itself to ``peers`` local participants.

    A loopback-only UDP transport (127.0.0.1) with a larger ``maxInitialPeersRange``, so that more than
    :data:`LOCALHOST_PEERS` processes (eight cameras are 40) all discover each other; nothing leaves the machine.
    Beside it the shared-memory transport of :data:`LARGE_DATA_PROFILE` (an 8 MB segment) carries the images.
    """
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large_{peers}</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_loopback_{peers}</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{peers}</maxInitialPeersRange>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loopback_{peers}_peers" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large_{peers}</transport_id>
        <transport_id>udp_loopback_{peers}</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
""")
    return path


def many_process_environment(env: dict[str, str], processes: int, folder: Path) -> dict[str, str]:
    """Return ``env`` with a :func:`loopback_peers_profile` when ``processes`` exceed :data:`LOCALHOST_PEERS`.

    Unchanged when the user set their own Fast DDS profile (not :data:`LARGE_DATA_PROFILE`, which this one
    replaces), or for fewer processes.
    """
    chosen = [env.get(name, "").strip() for name in PROFILE_VARIABLES]
    if processes <= LOCALHOST_PEERS - 2 or any(path and path != str(LARGE_DATA_PROFILE) for path in chosen):
        return env  # 2: room for the user's own
    return {**env, **profile_variables(loopback_peers_profile(folder / "fastdds_loopback_peers.xml", processes + 8))}
