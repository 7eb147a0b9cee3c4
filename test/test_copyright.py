# SPDX-License-Identifier: Apache-2.0
# Not skipped on purpose: the files owned by the other engineers of issue 9 get their SPDX headers from
# the lead at the end of the issue; until then this test names them.
"""The copyright check, in the place of ament's test_copyright: an SPDX line on every Python file.

Every ``.py`` file of the linted folders starts with ``# SPDX-License-Identifier: <license>``, the
license that package.xml names (optionally after a shebang line); setup.py and the LICENSE file
name the same license.
"""

import re
import xml.etree.ElementTree as ElementTree

import pytest

from test.conftest import REPO
from test.test_lint import LINTED


def package_license() -> str:
    return ElementTree.parse(REPO / "package.xml").getroot().findtext("license").strip()


def python_files() -> list:
    files = []
    for name in LINTED:
        path = REPO / name
        files.extend([path] if path.is_file() else sorted(path.rglob("*.py")) if path.is_dir() else [])
    return [f for f in files if "__pycache__" not in f.parts]


def has_spdx_header(text: str, license_id: str) -> bool:
    lines = text.splitlines()
    if lines and lines[0].startswith("#!"):
        lines = lines[1:]
    return bool(lines) and lines[0] == f"# SPDX-License-Identifier: {license_id}"


def test_every_python_file_starts_with_the_spdx_line():
    license_id = package_license()
    missing = [str(f.relative_to(REPO)) for f in python_files() if not has_spdx_header(f.read_text(), license_id)]
    header = f"# SPDX-License-Identifier: {license_id}"
    if missing:
        pytest.fail(f"{len(missing)} files without {header!r}:\n" + "\n".join(missing), pytrace=False)


def test_setup_py_and_license_file_name_the_package_xml_license():
    license_id = package_license()
    assert license_id == "Apache-2.0"  # the LICENSE text below is this one's
    assert re.search(rf'license="{re.escape(license_id)}"', (REPO / "setup.py").read_text())
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text


def test_header_rule():
    assert has_spdx_header("# SPDX-License-Identifier: MIT\n", "MIT")
    assert has_spdx_header("#!/usr/bin/env python3\n# SPDX-License-Identifier: MIT\n", "MIT")
    assert not has_spdx_header('"""Docstring."""\n# SPDX-License-Identifier: MIT\n', "MIT")
    assert not has_spdx_header("", "MIT")
