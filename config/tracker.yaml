# Default parameters of the tracking stage. Used by `cnn-fct track --config`, `make demo`
# and, on a ROS 2 install, by `ros2 run cnn_fct_tracker tracker_node --ros-args --params-file`.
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
