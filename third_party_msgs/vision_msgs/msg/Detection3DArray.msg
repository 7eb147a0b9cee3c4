# The 3-D detections of one input.

std_msgs/Header header

Detection3D[] detections
