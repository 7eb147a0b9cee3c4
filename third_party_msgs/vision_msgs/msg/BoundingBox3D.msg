# A box in 3-D, placed and turned about its centre (6 degrees of freedom); metres.

# Position and orientation of the box centre.
geometry_msgs/Pose center

# Full extent of the box along its own axes, metres.
geometry_msgs/Vector3 size
