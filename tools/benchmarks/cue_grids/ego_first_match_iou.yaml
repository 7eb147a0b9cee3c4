first_match_iou: [0.05, 0.1, 0.2]
