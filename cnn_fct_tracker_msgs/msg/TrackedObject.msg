# One tracked object, at the stamp of the TrackedObjectArray that carries it.

uint8 STATE_TENTATIVE=0     # born, waiting for min_hits matches; not in ~/tracks
uint8 STATE_CONFIRMED=1     # matched to a detection in this frame
uint8 STATE_COASTING=2      # confirmed, not matched in this frame, still reported (held by appearance)
uint8 STATE_LOST=3          # not matched, not reported; kept max_age_seconds in case it comes back

uint64 id                   # never reused within a session (TrackedObjectArray.session); ~/reset keeps counting
uint8 state                 # one of STATE_*
string class_id             # the detector's label, passed through (e.g. "person"); tracks never change class
float32 score               # score of the detection last matched
float64 age                 # seconds since the track was born
float64 time_since_update   # seconds since the last matched detection (0 when STATE_CONFIRMED)
uint32 hits                 # detections matched so far

# Image plane: pixels (x right, y down) and pixels per second.
vision_msgs/BoundingBox2D bbox  # the reported box (STATE_CONFIRMED, STATE_COASTING), else the Kalman estimate
float64 velocity_x          # px/s of the box centre (Kalman)
float64 velocity_y
float64 velocity_height     # px/s of the box height
# Kalman covariance of [center_x, center_y, velocity_x, velocity_y], row-major 4x4 (px², px²/s, px²/s²)
float64[16] image_covariance

# Ground plane, from the box's foot point (bottom centre), when the camera geometry is known
# (camera_info received and the mounting set, or tf with ground.target_frame). ground_valid false: unknown
# geometry, or the foot point is at or above the horizon or out of range; the fields are then NaN, never zeros
# pretending to be data. The same positions, for the reported tracks, are on ~/detections_3d.
bool ground_valid
# metres in TrackedObjectArray.ground_frame_id; z = 0 in ground.frame_id (the floor under the robot), in a
# target frame the floor's height there (0 for odom on a flat floor)
geometry_msgs/Point ground_position
# m/s in that frame, z = 0. In ground.frame_id: the Kalman image velocity through the pixel-to-ground Jacobian
# (relative to the robot). In a target frame: the slope of the track's own positions there over
# ground.velocity_window (the robot's motion removed; a track younger than a quarter of it: the chain rule).
geometry_msgs/Vector3 ground_velocity
# covariance of [x, y, velocity_x, velocity_y], row-major 4x4 (m², m²/s, m²/s²): the position and velocity
# blocks, each the image covariance through the pixel-to-ground Jacobian (in a target frame: the position block
# turned into it, the velocity block the slope's); position-velocity terms are not propagated (0). From the
# Kalman filter it is cautious: 3-9x the measured error (docs/ground_plane.md).
float64[16] ground_covariance
