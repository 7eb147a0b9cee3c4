min_hits: [1, 3]
