# SPDX-License-Identifier: Apache-2.0
"""A node process's ROS arguments (``--params-file``, ``-p``), read and checked before rcl parses them (no rclpy).

rcl refuses a params file that is not YAML, or not one it reads (``ros__parameter:`` misspelled), with a traceback
from ``rclpy.init``; a ``qos_overrides`` value out of range (``depth: -3``) makes the endpoint fail later with
another. :func:`check_params_files` says either in one ``ValueError`` naming the file (or ``-p`` argument) and the
key, which ``startup.run`` turns into one line and exit 2.
"""

from __future__ import annotations

import sys

import yaml

from ..core import config_io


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


def parameter_arguments(args: list[str] | None = None) -> list[tuple[str, str]]:
    """Return the ``-p NAME:=VALUE`` (``--param``) ROS arguments of ``args`` (``sys.argv`` by default), unparsed."""
    args = sys.argv if args is None else args
    found, ros = [], False
    for index, arg in enumerate(args):
        if arg in ("--ros-args", "--"):
            ros = arg == "--ros-args"
        elif ros and arg in ("-p", "--param") and index + 1 < len(args) and ":=" in args[index + 1]:
            name, value = args[index + 1].split(":=", 1)
            found.append((name.rsplit(":", 1)[-1], value))  # a node:name prefix names the node, not the parameter
    return found


def check_params_files(args: list[str] | None = None) -> None:
    """Refuse, before rcl parses them, the params files and QoS overrides that would end in an rcl traceback.

    A file that is not YAML (or not one rcl reads: ``ros__parameter:`` misspelled, a value before
    ``ros__parameters``) and a ``qos_overrides`` value out of range (``depth: -3``) or of an unknown policy:
    a ``ValueError`` naming the file (or the ``-p`` argument) and the key. Repeated keys are left for
    ``unknown_parameters.warn_unmatched_sections`` to warn about.
    """
    for path in params_files(args):
        config_io.check_qos_overrides(config_io.read_params_document(path, allow_repeated=True), path)
    for name, text in parameter_arguments(args):
        if name.startswith("qos_overrides."):
            try:
                value = yaml.safe_load(text)
            except yaml.YAMLError:
                value = text
            problem = config_io.qos_override_problem(name, value)
            if problem:
                raise ValueError(f"-p {name}:={text}: {problem}")
