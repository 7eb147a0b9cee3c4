# One 3-D detection: class hypotheses with a pose, and a box.

std_msgs/Header header

# Class hypotheses, each with the pose of the object; classes not listed score 0.
ObjectHypothesisWithPose[] results

# Box around the object.
BoundingBox3D bbox

# Identifier of the object across messages (the same object keeps its id); may be empty.
string id
