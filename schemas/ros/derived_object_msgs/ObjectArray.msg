# derived_object_msgs/ObjectArray: the objects seen at one time.
std_msgs/Header header
derived_object_msgs/Object[] objects
