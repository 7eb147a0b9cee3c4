direction_weight: [0.1, 0.2, 0.4]
