# autoware_auto_perception_msgs/TrackedObjectKinematics: note the wire order differs from
# autoware_perception_msgs (orientation_availability comes right after the pose).
uint8 UNAVAILABLE=0
uint8 SIGN_UNKNOWN=1
uint8 AVAILABLE=2

# Pose in the header frame; twist and acceleration in the object's own frame (x forward).
geometry_msgs/PoseWithCovariance pose_with_covariance
uint8 orientation_availability
geometry_msgs/TwistWithCovariance twist_with_covariance
geometry_msgs/AccelWithCovariance acceleration_with_covariance
bool is_stationary
