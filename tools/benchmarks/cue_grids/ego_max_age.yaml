max_age_seconds: [3.0]
