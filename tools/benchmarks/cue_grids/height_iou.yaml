height_iou: [true]
