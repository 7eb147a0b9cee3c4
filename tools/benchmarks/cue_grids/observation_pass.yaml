observation_pass: [true]
