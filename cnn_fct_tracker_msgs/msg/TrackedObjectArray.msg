# Every track the tracker keeps, for one detections message (published on tracker_node's ~/tracked_objects).

std_msgs/Header header      # stamp and frame_id of the detections (and image) the tracks are for
string session              # random, new at every tracker_node start: (session, id) is unique across restarts
string ground_frame_id      # frame of the ground_* fields (e.g. base_link); empty while no geometry is known
TrackedObject[] objects
