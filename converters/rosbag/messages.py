"""Decoding each supported message type into columns: object states, odometry poses, transforms.

Conventions, per type (what the senders document; ROS REP 103/105: x forward, y left, z up):
- derived_object_msgs/ObjectArray (CARLA bridge): pose, twist and accel of each object in the header frame
  (CARLA: "map"); size from `shape` (BOX: dimensions[0] = length, [1] = width; CYLINDER: 2 x radius);
  `id` is the object id.
- autoware_perception_msgs/TrackedObjects and autoware_auto_perception_msgs/TrackedObjects: pose in the
  header frame (Autoware: "map"); twist and acceleration in the object's own frame (x forward), so they
  are rotated by the object's yaw; size from `shape.dimensions` (x length, y width; CYLINDER: x diameter);
  the UUID is the object id; the class is the label of highest probability. Orientation
  UNAVAILABLE -> heading from the velocity; SIGN_UNKNOWN -> flipped to agree with the velocity.
- nav_msgs/Odometry: pose of `child_frame_id` in the header frame, twist in `child_frame_id` (REP 105).
  Used as the ego pose (a transform) or, for bags of one odometry topic per vehicle, as that vehicle.
- tf2_msgs/TFMessage (/tf, /tf_static): transforms parent (header.frame_id) -> child_frame_id.
"""

from __future__ import annotations

import numpy as np

from samllm.converters.rosbag.walker import Batch

DERIVED = "derived_object_msgs/msg/ObjectArray"
AUTOWARE = "autoware_perception_msgs/msg/TrackedObjects"
AUTOWARE_AUTO = "autoware_auto_perception_msgs/msg/TrackedObjects"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
OBJECT_TYPES = (DERIVED, AUTOWARE, AUTOWARE_AUTO)

CLASSES = ["unknown", "car", "truck", "bus", "van", "motorcycle", "bicycle", "pedestrian"]
_C = {name: i for i, name in enumerate(CLASSES)}
# derived_object_msgs/Object.classification -> unified class
DERIVED_CLASSES = {4: "pedestrian", 5: "bicycle", 6: "car", 7: "truck", 8: "motorcycle", 9: "unknown"}
# autoware ObjectClassification.label -> unified class (TRAILER counts as a truck)
AUTOWARE_CLASSES = {
    1: "car",
    2: "truck",
    3: "bus",
    4: "truck",
    5: "motorcycle",
    6: "bicycle",
    7: "pedestrian",
}


def _frame(name: str) -> str:
    return name.lstrip("/")


class Decoder:
    """Paths to extract for one type and the conversion of a walked batch into columns.

    Object decoders return one entry per object state: key (index into `keys`: the source's object id
    as text: the id, the UUID in hex), t_ns (stamp, ns), frame (index into `frames`, frame_id without a
    leading "/"), pos (n, 3) m, quat (n, 4) x y z w, yaw_ok, sign_unknown, vel (n, 2) m/s and acc (n, 2)
    m/s^2 (in the frame's axes, or the object's own axes when the decoder's `vel_body`), length and
    width (m, nan when not given), cls (index into CLASSES). Odometry and TF decoders return samples of
    transforms parent -> child (pose of the child in the parent).
    """

    paths: list[str] = []

    def stamps(self, b: Batch) -> np.ndarray:
        sec = b.values["header.stamp.sec"].astype(np.int64)
        return sec * 1_000_000_000 + b.values["header.stamp.nanosec"].astype(np.int64)


class ObjectDecoder(Decoder):
    """Common part of the object-list types: interning of frames and ids across batches."""

    vel_body = False
    has_acc = True

    def __init__(self) -> None:
        self.keys: dict[str, int] = {}
        self.frames: dict[str, int] = {}

    def _frames(self, b: Batch, n_obj: np.ndarray, obj_path: str | None) -> np.ndarray:
        names = b.strings["header.frame_id"]
        codes = np.array([self.frames.setdefault(_frame(s), len(self.frames)) for s in names], np.int64)
        frame = np.repeat(codes[b.values["header.frame_id"]] if len(names) else np.zeros(0, np.int64), n_obj)
        if obj_path is not None and len(b.strings[obj_path]):
            onames = b.strings[obj_path]
            ocodes = np.array(
                [self.frames.setdefault(_frame(s), len(self.frames)) if s else -1 for s in onames]
            )
            own = ocodes[b.values[obj_path]]
            # An object's own non-empty frame_id wins over the array's.
            frame = np.where(own >= 0, own, frame)
        return frame

    def _intern_keys(self, raw: list[str]) -> np.ndarray:
        k = self.keys
        return np.array([k.setdefault(s, len(k)) for s in raw], np.int64)


class DerivedDecoder(ObjectDecoder):
    paths = [
        "header.stamp.sec",
        "header.stamp.nanosec",
        "header.frame_id",
        "objects[].header.frame_id",
        "objects[].id",
        "objects[].pose.position.x",
        "objects[].pose.position.y",
        "objects[].pose.position.z",
        "objects[].pose.orientation.x",
        "objects[].pose.orientation.y",
        "objects[].pose.orientation.z",
        "objects[].pose.orientation.w",
        "objects[].twist.linear.x",
        "objects[].twist.linear.y",
        "objects[].accel.linear.x",
        "objects[].accel.linear.y",
        "objects[].shape.type",
        "objects[].shape.dimensions[]",
        "objects[].classification",
    ]

    def decode(self, b: Batch, t_msg: np.ndarray) -> dict:
        v = b.values
        n_obj = b.counts["objects[]"]
        ids = v["objects[].id"]
        uniq, inv = np.unique(ids, return_inverse=True)
        key = self._intern_keys([str(int(u)) for u in uniq])[inv] if len(ids) else np.zeros(0, np.int64)
        dims = v["objects[].shape.dimensions[]"]
        nd = b.counts["objects[].shape.dimensions[]"]
        first = np.cumsum(nd) - nd
        d0, d1 = np.full(len(ids), np.nan), np.full(len(ids), np.nan)
        d0[nd > 0] = dims[first[nd > 0]]
        d1[nd > 1] = dims[first[nd > 1] + 1]
        stype = v["objects[].shape.type"]
        # SolidPrimitive: BOX=1 (x, y, z), SPHERE=2 (radius), CYLINDER=3 (height, radius), CONE=4.
        length = np.where(stype == 1, d0, np.where(stype == 2, 2 * d0, np.where(stype >= 3, 2 * d1, np.nan)))
        width = np.where(stype == 1, d1, np.where(stype == 2, 2 * d0, np.where(stype >= 3, 2 * d1, np.nan)))
        cls = np.array([_C[DERIVED_CLASSES.get(int(c), "unknown")] for c in range(256)], np.int16)[
            v["objects[].classification"]
        ]
        quat = np.stack([v[f"objects[].pose.orientation.{c}"] for c in "xyzw"], axis=1)
        return {
            "key": key,
            "t_ns": np.repeat(t_msg, n_obj),
            "frame": self._frames(b, n_obj, "objects[].header.frame_id"),
            "pos": np.stack([v[f"objects[].pose.position.{c}"] for c in "xyz"], axis=1),
            "quat": quat,
            "yaw_ok": np.linalg.norm(quat, axis=1) > 0.5,
            "sign_unknown": np.zeros(len(ids), bool),
            "vel": np.stack([v["objects[].twist.linear.x"], v["objects[].twist.linear.y"]], axis=1),
            "acc": np.stack([v["objects[].accel.linear.x"], v["objects[].accel.linear.y"]], axis=1),
            "length": length,
            "width": width,
            "cls": cls,
        }


class AutowareDecoder(ObjectDecoder):
    vel_body = True
    _k = "objects[].kinematics."
    paths = [
        "header.stamp.sec",
        "header.stamp.nanosec",
        "header.frame_id",
        "objects[].object_id.uuid",
        "objects[].classification[].label",
        "objects[].classification[].probability",
        _k + "pose_with_covariance.pose.position.x",
        _k + "pose_with_covariance.pose.position.y",
        _k + "pose_with_covariance.pose.position.z",
        _k + "pose_with_covariance.pose.orientation.x",
        _k + "pose_with_covariance.pose.orientation.y",
        _k + "pose_with_covariance.pose.orientation.z",
        _k + "pose_with_covariance.pose.orientation.w",
        _k + "orientation_availability",
        _k + "twist_with_covariance.twist.linear.x",
        _k + "twist_with_covariance.twist.linear.y",
        _k + "acceleration_with_covariance.accel.linear.x",
        _k + "acceleration_with_covariance.accel.linear.y",
        "objects[].shape.type",
        "objects[].shape.dimensions.x",
        "objects[].shape.dimensions.y",
    ]

    def decode(self, b: Batch, t_msg: np.ndarray) -> dict:
        v, k = b.values, self._k
        n_obj = b.counts["objects[]"]
        uuid = v["objects[].object_id.uuid"]
        n = len(uuid)
        if n:
            rows = np.ascontiguousarray(uuid).view(np.dtype((np.void, 16))).ravel()
            uniq, inv = np.unique(rows, return_inverse=True)
            key = self._intern_keys([bytes(u).hex() for u in uniq])[inv]
        else:
            key = np.zeros(0, np.int64)
        # Class: the label with the highest probability among each object's classifications.
        nc = b.counts["objects[].classification[]"]
        label, prob = v["objects[].classification[].label"], v["objects[].classification[].probability"]
        cls = np.zeros(n, np.int16)
        if len(label):
            owner = np.repeat(np.arange(n), nc)
            order = np.lexsort((-prob, owner))
            firsts = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
            table = np.array([_C[AUTOWARE_CLASSES.get(c, "unknown")] for c in range(256)], np.int16)
            cls[owner[firsts]] = table[label[firsts]]
        quat = np.stack([v[f"{k}pose_with_covariance.pose.orientation.{c}"] for c in "xyzw"], axis=1)
        avail = v[k + "orientation_availability"]
        stype = v["objects[].shape.type"]
        dx, dy = v["objects[].shape.dimensions.x"], v["objects[].shape.dimensions.y"]
        return {
            "key": key,
            "t_ns": np.repeat(t_msg, n_obj),
            "frame": self._frames(b, n_obj, None),
            "pos": np.stack([v[f"{k}pose_with_covariance.pose.position.{c}"] for c in "xyz"], axis=1),
            "quat": quat,
            "yaw_ok": (avail != 0) & (np.linalg.norm(quat, axis=1) > 0.5),
            "sign_unknown": avail == 1,
            "vel": np.stack(
                [
                    v[k + "twist_with_covariance.twist.linear.x"],
                    v[k + "twist_with_covariance.twist.linear.y"],
                ],
                axis=1,
            ),
            "acc": np.stack(
                [
                    v[k + "acceleration_with_covariance.accel.linear.x"],
                    v[k + "acceleration_with_covariance.accel.linear.y"],
                ],
                axis=1,
            ),
            # Shape: BOUNDING_BOX=0 (x length, y width), CYLINDER=1 (x diameter), POLYGON=2 (x, y extent).
            "length": np.where(dx > 0, dx, np.nan),
            "width": np.where(stype == 1, np.where(dx > 0, dx, np.nan), np.where(dy > 0, dy, np.nan)),
            "cls": cls,
        }


class OdometryDecoder(Decoder):
    paths = [
        "header.stamp.sec",
        "header.stamp.nanosec",
        "header.frame_id",
        "child_frame_id",
        "pose.pose.position.x",
        "pose.pose.position.y",
        "pose.pose.position.z",
        "pose.pose.orientation.x",
        "pose.pose.orientation.y",
        "pose.pose.orientation.z",
        "pose.pose.orientation.w",
        "twist.twist.linear.x",
        "twist.twist.linear.y",
    ]

    def decode(self, b: Batch, t_msg: np.ndarray) -> dict:
        v = b.values
        return {
            "t_ns": t_msg,
            "parent": [_frame(b.strings["header.frame_id"][c]) for c in v["header.frame_id"]],
            "child": [_frame(b.strings["child_frame_id"][c]) for c in v["child_frame_id"]],
            "pos": np.stack([v[f"pose.pose.position.{c}"] for c in "xyz"], axis=1),
            "quat": np.stack([v[f"pose.pose.orientation.{c}"] for c in "xyzw"], axis=1),
            "vel": np.stack([v["twist.twist.linear.x"], v["twist.twist.linear.y"]], axis=1),
        }


class TFDecoder(Decoder):
    _t = "transforms[]."
    paths = [
        _t + "header.stamp.sec",
        _t + "header.stamp.nanosec",
        _t + "header.frame_id",
        _t + "child_frame_id",
        _t + "transform.translation.x",
        _t + "transform.translation.y",
        _t + "transform.translation.z",
        _t + "transform.rotation.x",
        _t + "transform.rotation.y",
        _t + "transform.rotation.z",
        _t + "transform.rotation.w",
    ]

    def stamps(self, b: Batch) -> np.ndarray:
        # A TFMessage has no header of its own; its stamp for log-time purposes is unused.
        return np.zeros(b.num_messages, np.int64)

    def decode(self, b: Batch, t_msg: np.ndarray, use_log: bool) -> dict:
        v, t = b.values, self._t
        n = b.counts["transforms[]"]
        stamp = v[t + "header.stamp.sec"].astype(np.int64) * 1_000_000_000 + v[
            t + "header.stamp.nanosec"
        ].astype(np.int64)
        if use_log:
            stamp = np.repeat(t_msg, n)
        return {
            "t_ns": stamp,
            "parent": [_frame(b.strings[t + "header.frame_id"][c]) for c in v[t + "header.frame_id"]],
            "child": [_frame(b.strings[t + "child_frame_id"][c]) for c in v[t + "child_frame_id"]],
            "pos": np.stack([v[f"{t}transform.translation.{c}"] for c in "xyz"], axis=1),
            "quat": np.stack([v[f"{t}transform.rotation.{c}"] for c in "xyzw"], axis=1),
        }


def decoder_for(msgtype: str) -> Decoder | None:
    """A fresh decoder for a supported type, None for others."""
    if msgtype == DERIVED:
        return DerivedDecoder()
    if msgtype in (AUTOWARE, AUTOWARE_AUTO):
        return AutowareDecoder()
    if msgtype == ODOMETRY:
        return OdometryDecoder()
    if msgtype == TF:
        return TFDecoder()
    return None
