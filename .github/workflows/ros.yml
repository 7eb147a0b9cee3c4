# Build and test on a real ROS 2 Jazzy install (rosdep + colcon); .ci/run covers the PyPI venv.
# rosdep installs package.xml's keys; what it cannot provide (TrackEval, no key) or would install unpinned
# (the -pip keys: rosbags, onnxruntime, filterpy, ruff) is pip-installed first, pinned as in requirements/.
name: ros-jazzy
on: [push, pull_request]
jobs:
  colcon:
    runs-on: ubuntu-24.04
    env:
      # rosdep's pip keys on Ubuntu 24.04 (PEP 668); DDS on loopback for every test.
      PIP_BREAK_SYSTEM_PACKAGES: "1"
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    steps:
      - uses: ros-tooling/setup-ros@v0.7
        with:
          required-ros-distributions: jazzy
      # The README's workspace: the repository cloned as src/cnn_fct_tracker.
      - uses: actions/checkout@v4
        with:
          path: readme_ws/src/cnn_fct_tracker
      - name: The README's rosdep line resolves every key of both packages
        working-directory: readme_ws
        run: |
          rosdep update --rosdistro jazzy
          rosdep install --rosdistro jazzy --from-paths src src/cnn_fct_tracker/cnn_fct_tracker_msgs --ignore-src -y \
            --simulate
      - name: Python packages rosdep cannot provide, or would not pin
        run: |
          pins=$(grep -hE '^(rosbags|onnxruntime|ruff|tabulate|hypothesis)==' readme_ws/src/cnn_fct_tracker/requirements/runtime.txt readme_ws/src/cnn_fct_tracker/requirements/dev.txt)
          python3 -m pip install --break-system-packages $pins
          # Without their dependencies: trackeval declares opencv-python (5.x), which would shadow python3-opencv;
          # filterpy's (numpy, scipy, matplotlib) are rosdep keys of package.xml.
          python3 -m pip install --break-system-packages --no-deps \
            $(grep -E '^trackeval==' readme_ws/src/cnn_fct_tracker/requirements/no-deps.txt) \
            $(grep -E '^filterpy==' readme_ws/src/cnn_fct_tracker/requirements/dev.txt)
          python3 -m ruff --version
          rm -rf readme_ws
      - uses: ros-tooling/action-ros-ci@v0.4
        with:
          # cnn_fct_tracker_msgs sits inside the repository (colcon never looks into a package's folders):
          # name its folder as a base path of its own, as the README's colcon line does.
          package-name: cnn_fct_tracker_msgs cnn_fct_tracker
          target-ros2-distro: jazzy
          colcon-defaults: |
            {"build": {"base-paths": ["src", "src/${{ github.event.repository.name }}/cnn_fct_tracker_msgs"]},
             "list": {"base-paths": ["src", "src/${{ github.event.repository.name }}/cnn_fct_tracker_msgs"]}}
