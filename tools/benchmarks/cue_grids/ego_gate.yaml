gate_threshold: [6.0, 20.0, 1000.0]
