# A batch of transforms, as published on /tf and /tf_static: each the pose of child_frame_id in header.frame_id.
geometry_msgs/TransformStamped[] transforms
