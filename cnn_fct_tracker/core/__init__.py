# SPDX-License-Identifier: Apache-2.0
"""ROS-free core of cnn_fct_tracker: the algorithms and data handling, no message types.

Wings over a base of value types (``boxes``, ``detections``, ``numeric``, ``validation``, ``crops``,
``model_files``, ``output_paths``, ``config_io``):

- ``detection``: Otsu segmentation, the detector backends (CNN + SVM, ONNX, Darknet, HOG) and their routing;
- ``appearance``: re-ID networks and the detector's CNN as appearance features;
- ``tracking``: the tracker's phases over a track table and its stages (Kalman, FCT, PSO, memory, camera motion);
- ``data``: MOTChallenge sequences and results, synthetic scenes, evaluation, detection metrics, overlays;
- ``runtime``: frame admission, timing, counters, health, the per-frame session and offline tracking;
- ``training``: training the CNN + SVM detectors and their held-out reports.

Imported at module level: numpy, scipy, OpenCV and PyYAML only. onnxruntime is imported when an ONNX model is
opened (``model_files``), torch only by ``training`` and the torch backends (``detection.cnn_svm``,
``detection.dense_detector``), scikit-learn only by ``training``, TrackEval only when evaluating. Nothing here
imports rclpy or any ROS message package (``test/test_core_imports_without_ros.py``); the wings' imports are in
``docs/architecture.md``.
"""
