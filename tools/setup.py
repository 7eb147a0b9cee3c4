# SPDX-License-Identifier: Apache-2.0
"""The lab, bench and tuning tools of cnn_fct_tracker: a package of their own, never installed on a robot."""

from setuptools import find_packages, setup

setup(
    name="cnn_fct_lab",
    version="0.1.0",
    packages=find_packages(include=["cnn_fct_lab", "cnn_fct_lab.*"]),
    python_requires=">=3.10",
    # The runtime package with its training extra (the bench trains the CNN + SVM detectors), plus what only the
    # tools use: the bench report's plots. Pinned in requirements/ (runtime, training, dev).
    install_requires=["cnn_fct_tracker[train]", "matplotlib"],
    entry_points={"console_scripts": ["cnn-fct-lab = cnn_fct_lab.cli:main"]},
    license="Apache-2.0",
    description="Lab (network hosts, faults), bench and tuning tools of cnn_fct_tracker",
)
