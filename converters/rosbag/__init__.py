"""ROS 1 / ROS 2 bags -> unified Recordings.

Public face: `looks_like_rosbag(path)` (by content) and `read_bag(path, topic=None, lanes=None,
time_source="header", rate=25.0, max_gap=0.5, fixed_frames=..., tf_tolerance=0.2, recording_id=None)
-> list[Recording]`, one Recording per object topic.

Inputs: ROS 1 `.bag`; ROS 2 bag folders (sqlite3 or mcap storage), bare `.db3` and `.mcap` files (ros2
profile through rosbags; ros1msg MCAP through the `mcap` package). Types: derived_object_msgs/ObjectArray
(ROS 1 and Humble+ wire forms), autoware_perception_msgs/TrackedObjects, autoware_auto_perception_msgs/
TrackedObjects, nav_msgs/Odometry (the ego pose, or one vehicle per topic when the bag has no object list),
tf2_msgs/TFMessage. Definitions: what the bag embeds, else schemas/ros/ (see `typedefs`). Topics that
cannot be decoded are skipped with a `RosbagWarning` naming them.

Semantics (each module's docstring has the details):
- Time: header stamps by default (`time_source="header"`), the bag's log (receive) time with "log".
  t = 0 at the first state of the recording; frame k at t = k / rate; meta first_frame = 0.
  meta time_origin_ns (and extra_metadata["rosbag.t0_ns"]) holds the bag-clock stamp of frame 0; MCAP
  outputs keep the bag clock (log time = time_origin_ns + t), so they overlay the bag in Foxglove.
- Frames: objects in a fixed frame (map, world, odom, earth, utm) are used as they are; objects in any
  other frame are moved into the topmost fixed frame above it with the ego odometry (nav_msgs/Odometry whose
  child_frame_id is that frame, interpolated to each stamp), else with /tf (+ /tf_static). Their
  velocities and accelerations are then derived from the moved positions, since a twist measured in a
  moving frame is ambiguous (extra_metadata["rosbag.velocity"] says which).
- Resampling to `rate` Hz by linear interpolation within each track; a gap over `max_gap` s splits the
  track. Agent ids are 1..N in order of first frame; extra_metadata["rosbag.agent_ids"] is JSON
  {"columns": ["agent_id", "source_id", "segment"], "rows": [...]}: the source id is the message's object
  id (derived_object_msgs), the UUID in hex (Autoware) or the topic (odometry); segment counts the pieces
  of a split track from 0.
- Lanes: from `lanes=FILE` (straight road description, see `road`), else inferred from the lateral
  distribution of the tracks (meta lanes_inferred = True); lane ids per agent per frame follow.
"""

from samllm.converters.rosbag.convert import RosbagWarning, read_bag
from samllm.converters.rosbag.detect import looks_like_rosbag

__all__ = ["RosbagWarning", "looks_like_rosbag", "read_bag"]
