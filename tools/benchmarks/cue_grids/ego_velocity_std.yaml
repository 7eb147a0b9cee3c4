kalman.velocity_std: [0.0015625, 0.003125, 0.0125, 0.025]
