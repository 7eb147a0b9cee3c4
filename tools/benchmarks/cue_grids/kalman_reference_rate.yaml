kalman.reference_frame_rate: [30.0]
