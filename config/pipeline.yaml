# Defaults of every stage, one section per node; generated from the config dataclasses
# (test_config_io checks they agree). Used by `ros2 launch`, `cnn-fct graph --params-file` and `make demo`.
segmentation_node:
  ros__parameters:
    background_model: approx_median
    learning_rate: 0.02
    min_threshold: 18
    blur_kernel: 5
    open_kernel: 3
    close_kernel: 9
    min_area: 150
    max_area_fraction: 0.5
    min_aspect: 0.8
    max_aspect: 6.0
    warmup_frames: 5
detection_node:
  ros__parameters:
    backend: regions
    model_path: ''
    input_size: 416
    score_threshold: 0.1
    nms_iou: 0.6
    max_detections: 300
    threads: 2
tracker_node:
  ros__parameters:
    high_score_threshold: 0.6
    low_score_threshold: 0.1
    new_track_score_threshold: 0.7
    first_match_iou: 0.2
    second_match_iou: 0.5
    tentative_match_iou: 0.3
    fuse_score: true
    min_hits: 3
    max_age: 30
    gate_threshold: 9.4877
    max_tracks: 1000
    kalman:
      position_std: 0.05
      velocity_std: 0.00625
      aspect_std: 0.1
