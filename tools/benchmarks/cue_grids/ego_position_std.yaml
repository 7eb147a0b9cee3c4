kalman.position_std: [0.025, 0.1]
