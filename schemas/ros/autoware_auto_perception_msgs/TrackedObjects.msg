# autoware_auto_perception_msgs/TrackedObjects (Autoware before May 2024), topic
# /perception/object_recognition/tracking/objects.
std_msgs/Header header
autoware_auto_perception_msgs/TrackedObject[] objects
