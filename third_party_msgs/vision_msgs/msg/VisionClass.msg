# A key value pair that maps an integer class_id to a string class label
#   in computer vision systems.

# The int value that identifies the class.
# Elements identified with 65535, the maximum uint16 value are assumed
#   to belong to the "UNLABELED" class. For vision_msgs/Detection*D a
#   class_id of 65535 should be "UNLABELED"
uint16 class_id

# The name of the class represented by the class_id
string class_name
