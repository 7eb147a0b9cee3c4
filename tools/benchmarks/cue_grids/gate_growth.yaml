gate_growth: [0.25, 0.5, 1.0]
