consensus_shift: [true]
