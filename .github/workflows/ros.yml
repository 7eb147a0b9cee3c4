# Build and test on a real ROS 2 Jazzy install (rosdep + colcon); .ci/run covers the PyPI venv.
name: ros-jazzy
on: [push, pull_request]
jobs:
  colcon:
    runs-on: ubuntu-24.04
    steps:
      - uses: ros-tooling/setup-ros@v0.7
        with:
          required-ros-distributions: jazzy
      - name: Python packages without a rosdep key
        run: |
          python3 -m pip install --break-system-packages rosbags==0.11.9 onnxruntime hypothesis tabulate
          python3 -m pip install --break-system-packages --no-deps trackeval==1.3.0
      - uses: ros-tooling/action-ros-ci@v0.4
        with:
          package-name: cnn_fct_tracker
          target-ros2-distro: jazzy
        env:
          ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
