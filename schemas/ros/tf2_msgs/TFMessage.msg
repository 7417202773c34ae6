# tf2_msgs/TFMessage, as published on /tf and /tf_static.
geometry_msgs/TransformStamped[] transforms
