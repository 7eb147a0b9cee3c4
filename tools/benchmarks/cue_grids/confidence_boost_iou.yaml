confidence_boost_iou: [0.3, 0.5, 0.7]
