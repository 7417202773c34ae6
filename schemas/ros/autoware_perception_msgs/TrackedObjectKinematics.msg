# Only position is available, orientation is empty.
uint8 UNAVAILABLE=0
# The orientation is determined only up to a sign flip.
uint8 SIGN_UNKNOWN=1
# The full orientation is available.
uint8 AVAILABLE=2

# Pose in the header frame; twist and acceleration in the object's own frame (x forward).
geometry_msgs/PoseWithCovariance pose_with_covariance
geometry_msgs/TwistWithCovariance twist_with_covariance
geometry_msgs/AccelWithCovariance acceleration_with_covariance

uint8 orientation_availability
bool is_stationary
