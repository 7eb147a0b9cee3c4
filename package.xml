<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cnn_fct_tracker</name>
  <version>0.1.0</version>
  <description>
    Multi-object (people) tracking with the CNN-FCT method: Otsu segmentation, CNN + SVM detection,
    Fast Compressive Tracking appearance, Kalman filtering, PSO refinement and identity memory,
    as ROS 2 nodes exchanging sensor_msgs/Image and vision_msgs/Detection2DArray.
  </description>
  <maintainer email="cnn-fct-tracker@example.invalid">cnn_fct_tracker developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2: the nodes (rclpy, lifecycle nodes, parameters), their messages and services, the launch file. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>vision_msgs</exec_depend>
  <!-- tf (ground.target_frame): tf2_ros's buffer and listener where installed; without it (a PyPI venv) the node
       reads /tf and /tf_static itself, as tf2_msgs/TFMessage (built by scripts/build_interfaces.sh there). -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>tf2_ros_py</exec_depend>
  <!-- This repository's interface package (cnn_fct_tracker_msgs/): the tracked-objects messages. -->
  <exec_depend>cnn_fct_tracker_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python, runtime: the core, the nodes and the user's CLI verbs. rosbags (bag_player, track_recorder,
       cnn-fct mot2bag/graph) and onnxruntime (the ONNX detector backends, cnn_svm_pretrained and the re-ID
       network) have no system package: their rosdep keys install them with pip. tqdm draws the CLI's progress
       bars (imported only on a terminal).
       Not declarable: TrackEval (cnn-fct eval, the evaluation tests) has no rosdep key. Install it with
       pip, without its dependencies (it pins an opencv-python that shadows python3-opencv), plus
       tabulate; .github/workflows/ros.yml shows how. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>

  <!-- Python, training only: torch and scikit-learn train the CNN + SVM detectors (cnn-fct train-detector)
       and torch runs the two torch-based backends (cnn_svm, cnn_svm_dense); both are imported lazily, only
       there. A robot that runs the ONNX backends does not install them; a training machine asks for them:
       CNN_FCT_TRAINING=1 rosdep install ... (the condition is read from the environment, REP 149). -->
  <exec_depend condition="$CNN_FCT_TRAINING == 1">python3-torch</exec_depend>
  <exec_depend condition="$CNN_FCT_TRAINING == 1">python3-sklearn</exec_depend>

  <!-- Tests: pytest with hypothesis; filterpy is the independent Kalman reference of test_kalman;
       ruff is the linter of test_lint (pins: requirements/dev.txt); torch and scikit-learn for the training
       tests; matplotlib for the tests of the lab's bench plots (tools/cnn_fct_lab, not installed on a robot). -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-filterpy-pip</test_depend>
  <test_depend>python3-ruff-pip</test_depend>
  <test_depend>python3-torch</test_depend>
  <test_depend>python3-sklearn</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <!-- test_workspace resolves the README's rosdep paths with catkin_pkg (rosdep's package discovery);
       test_launch reads setup.py's data_files through setuptools. -->
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>python3-setuptools</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
