score_aware_age: [true]
