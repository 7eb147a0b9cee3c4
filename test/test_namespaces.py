# SPDX-License-Identifier: Apache-2.0
"""One params file, nodes in several namespaces: each gets the sections rcl matches to its fully qualified name.

Real tracker_node processes (``python -m``, ``-r __ns:=/camN``) on a private ROS domain; their parameter
values are read over their parameter services, as ``ros2 param get`` would.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from cnn_fct_tracker.core import config_io
from test.conftest import REPO, private_domain_environment
from test.test_config_io import TWO_CAMERAS

pytestmark = pytest.mark.slow

NAMES = ["max_age_seconds", "min_hits", "kalman.position_std", "kalman.aspect_std", "use_fct"]


def start_tracker(namespace: str, params_file, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.nodes.tracker_node", "--ros-args",
                             "-r", f"__ns:={namespace}", "--params-file", str(params_file)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO, env=env)


def stop(processes: list[subprocess.Popen]) -> str:
    """Stop the processes and return what they logged."""
    logs = []
    for process in processes:
        if process.returncode is not None:  # stopped already (its log was read)
            continue
        process.terminate()
        try:
            logs.append(process.communicate(timeout=20)[0])
        except subprocess.TimeoutExpired:
            process.kill()
            logs.append(process.communicate()[0])
    return "\n".join(logs)


def get_parameters(domain_id: int, nodes: list[str], names: list[str], processes: list[subprocess.Popen],
                   timeout: float = 60.0) -> dict[str, dict]:
    """Ask each node's ``get_parameters`` service for ``names``; returns ``{node: {name: value}}``.

    Fails at once, with its log, if one of the ``processes`` ends first.
    """
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    client_node = rclpy.create_node("namespaces_test_client", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    try:
        values = {}
        for fqn in nodes:
            client = client_node.create_client(GetParameters, f"{fqn}/get_parameters")
            deadline = time.monotonic() + timeout
            while not client.service_is_ready():
                ended = [p for p in processes if p.poll() is not None]
                assert not ended and time.monotonic() < deadline, \
                    f"{fqn}/get_parameters never appeared:\n{stop(processes)}"
                executor.spin_once(timeout_sec=0.2)
            future = client.call_async(GetParameters.Request(names=names))
            executor.spin_until_future_complete(future, timeout_sec=timeout)
            assert future.done(), f"{fqn}/get_parameters did not answer"
            values[fqn] = {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}
        return values
    finally:
        executor.shutdown()
        client_node.destroy_node()
        rclpy.shutdown(context=context)


def test_one_params_file_configures_tracker_nodes_in_two_namespaces(tmp_path):
    params = tmp_path / "two_cameras.yaml"
    params.write_text(TWO_CAMERAS)  # /** and /**/tracker_node common, then /cam0/..., /*/..., /cam1/...
    env = private_domain_environment()
    processes = [start_tracker(namespace, params, env) for namespace in ("/cam0", "/cam1")]
    try:
        values = get_parameters(int(env["ROS_DOMAIN_ID"]), ["/cam0/tracker_node", "/cam1/tracker_node"], NAMES,
                                processes)
    finally:
        log = stop(processes)
    # Hand-written from the file: the namespaced sections win over the common ones written before them.
    assert values["/cam0/tracker_node"] == {"max_age_seconds": 3.1, "min_hits": 4, "kalman.position_std": 0.07,
                                            "kalman.aspect_std": 0.3, "use_fct": False}, log
    assert values["/cam1/tracker_node"] == {"max_age_seconds": 1.7, "min_hits": 4, "kalman.position_std": 0.07,
                                            "kalman.aspect_std": 0.3, "use_fct": False}, log
    # The offline reader (cnn-fct --config) reads the same file the same way.
    for fqn, got in values.items():
        offline = config_io.load_yaml_parameters(params, fqn)
        assert {name: got[name] for name in offline if name in got} == offline
    assert "none applies" not in log, log


def test_a_plain_section_is_dropped_for_a_namespaced_node_and_warned_about_but_the_shipped_file_applies(tmp_path):
    plain = tmp_path / "plain.yaml"
    plain.write_text("tracker_node:\n  ros__parameters:\n    max_age_seconds: 7.7\n")
    shipped = tmp_path / "pipeline.yaml"  # the shipped file with one value changed, to see that it arrives
    text = (REPO / "config" / "pipeline.yaml").read_text()
    assert text.count("\n    max_age_seconds: 2.4\n") == 1
    shipped.write_text(text.replace("\n    max_age_seconds: 2.4\n", "\n    max_age_seconds: 5.5\n"))
    env = private_domain_environment()
    processes = [start_tracker("/cam0", plain, env), start_tracker("/cam1", shipped, env)]
    try:
        values = get_parameters(int(env["ROS_DOMAIN_ID"]), ["/cam0/tracker_node", "/cam1/tracker_node"],
                                ["max_age_seconds"], processes)
    finally:
        log = stop(processes)
    assert values["/cam0/tracker_node"]["max_age_seconds"] == 2.4, log  # rcl dropped the section: the default
    assert values["/cam1/tracker_node"]["max_age_seconds"] == 5.5, log
    assert "'tracker_node' name tracker_node but none applies to /cam0/tracker_node" in log, log
    assert "'/**/tracker_node'" in log and "Traceback" not in log, log
    assert log.count("none applies") == 1 and "declares no such parameter" not in log, log


def test_the_params_files_a_node_was_given_are_read_from_its_ros_arguments():
    from cnn_fct_tracker.nodes import startup

    args = ["tracker_node", "--params-file", "not_ros.yaml", "--ros-args", "-r", "__ns:=/cam0", "--params-file",
            "a.yaml", "--", "--params-file", "user.yaml", "--ros-args", "--params-file", "b.yaml", "-p", "x:=1"]
    assert startup.params_files(args) == ["a.yaml", "b.yaml"]
    assert startup.params_files(["tracker_node", "--ros-args", "--params-file"]) == []
