# Defaults of every stage, one section per node, written by `cnn-fct params` from the config
# dataclasses (a test checks they agree): the skeleton (Otsu regions, Kalman only, no model).
# Used by `cnn-fct graph` and `make demo`; `ros2 launch` reads config/method.yaml.
/**/segmentation_node:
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
/**/detection_node:
  ros__parameters:
    backend: regions
    model_path: ''
    input_size: 416
    score_threshold: 0.1
    nms_iou: 0.6
    max_detections: 300
    threads: 2
    letterbox: fit
    min_object_height: 0.0
    max_object_height: 0.0
/**/tracker_node:
  ros__parameters:
    high_score_threshold: 0.6
    low_score_threshold: 0.1
    new_track_score_threshold: 0.7
    first_match_iou: 0.2
    second_match_iou: 0.5
    tentative_match_iou: 0.3
    fuse_score: true
    score_scale: auto
    score_max: 1.0
    consensus_shift: false
    min_hits: 2
    max_age_seconds: 2.4
    gate_threshold: 6.0
    max_tracks: 1000
    report_detection_box: true
    use_fct: false
    use_memory: false
    use_cnn: false
    use_cmc: false
    seed: 0
    kalman:
      position_std: 0.05
      velocity_std: 0.00625
      aspect_std: 0.1
    fct:
      num_features: 64
      min_rects: 2
      max_rects: 3
      learning_rate: 0.85
      positive_radius: 4.0
      negative_inner_radius: 8.0
      negative_outer_radius: 38.0
      max_negatives: 40
      coarse_radius: 25.0
      coarse_step: 4.0
      fine_radius: 10.0
      fine_step: 1.0
      min_box_side: 6
      appearance_weight: 0.0
      max_coast_seconds: 0.2
      min_recovery_score: 0.1
      search: grid
      pso:
        num_particles: 30
        iterations: 10
        inertia: 0.7298
        cognitive: 1.49618
        social: 1.49618
        position_spread: 0.25
        size_spread: 0.08
        max_velocity: 0.2
    memory:
      max_entries: 200
      max_age_seconds: 12.0
      min_similarity: 0.75
      max_speed: 3.75
      position_margin: 1.0
      max_scale_change: 1.6
    embedding:
      backend: onnx
      model_path: ''
      threads: 2
      parallel_sessions: 1
      input_height: 0
      input_width: 0
      momentum: 0.9
      max_distance: 0.4
      weight: 0.7
      gate_threshold: .inf
      refresh_interval: 5
      max_crops_per_frame: 6
      max_batch: 32
      clean_iou: 0.3
      graph_optimisation: auto
    cmc:
      downscale: 4.0
      max_corners: 200
      quality_level: 0.01
      min_distance: 3.0
      flow_window: 11
      flow_levels: 2
      ransac_threshold: 2.0
      min_inliers: 12
      max_scale_change: 0.3
      mask_detections: true
      border: 0.02
