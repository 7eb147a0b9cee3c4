# SPDX-License-Identifier: Apache-2.0
import pkgutil
import subprocess
import sys

import cnn_fct_tracker.core as core


def test_core_imports_without_rclpy_or_messages():
    modules = [m.name for m in pkgutil.walk_packages(core.__path__, prefix="cnn_fct_tracker.core.")]
    assert "cnn_fct_tracker.core.tracking.tracker" in modules and "cnn_fct_tracker.core.boxes" in modules
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in modules)
        + "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.split('.')[0].endswith('_msgs'))\n"
        + "print(','.join(bad))\n"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert completed.stdout.strip() == "", f"core pulled in ROS modules: {completed.stdout}"
