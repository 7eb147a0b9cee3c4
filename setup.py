# SPDX-License-Identifier: Apache-2.0
"""ament_python package setup; also installs with plain pip into a venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "cnn_fct_tracker"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["dds_profiles/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/rviz", glob("rviz/*.rviz")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "setuptools",
        "numpy>=1.24",
        "scipy>=1.10",
        "opencv-python-headless>=4.10,<5",
        "PyYAML>=6",
        "onnxruntime",
        "rosbags",
        "tqdm",
    ],
    extras_require={
        # trackeval declares a dependency on opencv-python (5.x, without HOG); `make setup`
        # installs it with --no-deps beside opencv-python-headless<5. Install it the same way.
        "eval": ["matplotlib", "pillow", "tabulate"],
        # Training (cnn-fct train-detector) and the torch-based backends cnn_svm / cnn_svm_dense.
        "train": ["torch", "scikit-learn"],
        "test": ["pytest", "hypothesis", "filterpy", "ruff==0.8.6"],
    },
    zip_safe=True,
    maintainer="cnn_fct_tracker developers",
    maintainer_email="cnn-fct-tracker@example.invalid",
    description="CNN-FCT multi-object tracking as ROS 2 Jazzy nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cnn-fct = cnn_fct_tracker.cli:main",
            "segmentation_node = cnn_fct_tracker.nodes.segmentation_node:main",
            "detection_node = cnn_fct_tracker.nodes.detection_node:main",
            "tracker_node = cnn_fct_tracker.nodes.tracker_node:main",
            "bag_player = cnn_fct_tracker.nodes.bag_player:main",
            "track_recorder = cnn_fct_tracker.nodes.track_recorder:main",
            "pipeline_process = cnn_fct_tracker.nodes.pipeline_process:main",
        ],
    },
)
