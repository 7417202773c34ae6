# autoware_perception_msgs/TrackedObjects (Autoware, May 2024 on), topic
# /perception/object_recognition/tracking/objects.
std_msgs/Header header
autoware_perception_msgs/TrackedObject[] objects
