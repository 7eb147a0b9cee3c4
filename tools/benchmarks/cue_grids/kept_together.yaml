consensus_shift: [true, false]
height_iou: [true, false]
