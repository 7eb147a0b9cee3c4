# SPDX-License-Identifier: Apache-2.0
"""The paper's pipeline as a robot gets it by default: every stage's config of ``config/method.yaml``.

``ros2 launch cnn_fct_tracker pipeline.launch.py`` reads ``config/method.yaml`` (written by ``cnn-fct params
--method`` from :func:`method_stages`; a test keeps the two equal). Against the dataclass defaults
(``config/pipeline.yaml``, the skeleton the library, the CLI and the tests start from) it sets:

- **detection_node**: the store's deployable CNN + SVM (backend ``cnn_svm_pretrained``, model
  ``cnn_svm_pretrained``, which ``make models`` trains), one inference thread (two threads each in the detector
  and the re-ID network made the processes fight over 2 cores: docs/realtime.md).
- **tracker_node**: the full method, Kalman + FCT with the PSO search + identity memory + the CNN appearance cue
  on the store's re-ID network (``osnet_x0_25_msmt17``), at camera rate: crops at 192 x 96 (half the cost of
  256 x 128 for the same scores), one onnxruntime thread per session and one session per core but one, the
  detector's (``parallel_sessions: 0``, at most 4; 1 on 2 cores), FCT learning after the tracks are published
  (``defer_learning``, a node parameter, already its default).

A model that is not in the store stops the node's configure with one line naming the command that installs it
(never another backend in its place); ``params_file:=.../pipeline.yaml`` runs the skeleton without models.
"""

from __future__ import annotations

from typing import Any

from .. import model_store

#: The detection_node fields of the method that differ from :class:`DetectorConfig`'s defaults.
METHOD_DETECTOR = {"backend": "cnn_svm_pretrained", "model_path": "cnn_svm_pretrained", "threads": "1"}
#: The tracker_node components of the method (``--components`` syntax) and its other fields that differ.
METHOD_COMPONENTS = "kalman,fct,pso,memory,cnn"
METHOD_TRACKER = {"embedding.model_path": model_store.DEFAULT_REID_MODEL, "embedding.input_height": "192",
                  "embedding.input_width": "96", "embedding.threads": "1", "embedding.parallel_sessions": "0"}


def method_stages() -> dict[str, Any]:
    """Return ``node name -> config`` of the method: segmentation, detection and tracker configs (no file read)."""
    from ..config_io import stage_config, tracker_config_from
    from ..detection.detectors import DetectorConfig
    from ..detection.segmentation import SegmentationConfig

    detector = stage_config(DetectorConfig, "detection_node", None, [f"{k}={v}" for k, v in METHOD_DETECTOR.items()])
    tracker = tracker_config_from(None, METHOD_COMPONENTS, None, [f"{k}={v}" for k, v in METHOD_TRACKER.items()])
    return {"segmentation_node": SegmentationConfig(), "detection_node": detector, "tracker_node": tracker}
