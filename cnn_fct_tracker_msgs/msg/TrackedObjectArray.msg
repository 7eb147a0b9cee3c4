# Every track the tracker keeps, for one detections message (published on tracker_node's ~/tracked_objects).
#
# Which topic a planner reads: where people stand, ~/detections_3d (vision_msgs/Detection3DArray: the reported
# tracks, id = track ID, position and covariance in the ground frame) or this one (every kept track with its
# state, ground velocity and covariance); pixels (boxes in the image), ~/tracks (vision_msgs/Detection2DArray).

std_msgs/Header header      # stamp and frame_id of the detections (and image) the tracks are for
string session              # random, new at every tracker_node start: (session, id) is unique across restarts
# Frame of the ground_* fields: ground.target_frame (e.g. odom, map: from tf at the header's stamp, the robot's
# own motion removed) or, without one or while tf lacks it, ground.frame_id (e.g. base_link, relative to the
# robot); empty while no geometry is known.
string ground_frame_id
TrackedObject[] objects
