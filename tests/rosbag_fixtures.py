"""Test fixtures: write ROS bags with rosbags' own writers from a known unified Recording.

`write_bag(rec, path, storage, msgtype, frame)` turns the agents of `rec` into one object-list message per
frame (or one odometry topic per vehicle), serialized by rosbags (not by samllm's walker, so the reader is
checked against an independent serializer). Frames:
- "map": objects in the fixed frame, as they are;
- "ego": objects in "base_link" of a synthetic ego whose pose (EGO below) comes as nav_msgs/Odometry on
  /localization/kinematic_state at 50 Hz, stamps 10 ms off the objects';
- "tf": objects in "radar"; /tf_static has map -> odom and base_link -> radar, /tf has odom -> base_link
  at 50 Hz;
- "none": objects in "base_link" with no odometry and no /tf (a missing transform).
Header stamps are STAMP0_NS + t; log times 5 ms later.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from samllm.converters.highd import find_recordings, read_recording
from samllm.converters.rosbag.typedefs import base_fielddefs, samllm_fielddefs
from samllm.recording import Recording
from samllm.synthetic import write_synthetic_highd

STAMP0_NS = 1_700_000_000_000_000_000
LOG_DELAY_NS = 5_000_000
ODOM_RATE = 50.0
ODOM_OFFSET_S = 0.01
MAP_TO_ODOM = ((5.0, -3.0), 0.1)  # translation (m), yaw (rad)
BASE_TO_RADAR = ((1.5, 0.0), 0.0)
TOPICS = {
    "derived": ("/carla/objects", "derived_object_msgs/msg/ObjectArray"),
    "autoware": (
        "/perception/object_recognition/tracking/objects",
        "autoware_perception_msgs/msg/TrackedObjects",
    ),
    "autoware_auto": (
        "/perception/object_recognition/tracking/objects",
        "autoware_auto_perception_msgs/msg/TrackedObjects",
    ),
}
DERIVED_CLASS = {"car": 6, "truck": 7, "motorcycle": 8, "bicycle": 5, "pedestrian": 4}
AUTOWARE_CLASS = {"car": 1, "truck": 2, "bus": 3, "motorcycle": 5, "bicycle": 6, "pedestrian": 7}


def known_recording(
    tmp: Path, num_vehicles: int = 16, num_frames: int = 400, seed: int = 3, **kw
) -> Recording:
    """The embedded synthetic highD sample, read with the highD converter: every value is known."""
    prefix = write_synthetic_highd(
        Path(tmp) / "highd", num_vehicles=num_vehicles, num_frames=num_frames, seed=seed, **kw
    )
    return read_recording(find_recordings(prefix)[0])


def ego_pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The synthetic ego: x, y (m, map) and yaw (rad) at times t (s)."""
    return 50.0 + 30.0 * t, -20.0 + 0.5 * np.sin(0.3 * t), 0.05 * np.sin(0.2 * t)


def typestore(ros1: bool, humble: bool = True):
    """A rosbags typestore holding the base types and samllm's definitions of the chosen wire form."""
    ts = get_typestore(Stores.EMPTY)
    distro = None if ros1 else ("humble" if humble else "foxy")
    ts.register({**base_fielddefs(ros1, distro), **samllm_fielddefs(ros1 or not humble)})
    return ts


class _Writer:
    """rosbags writer of one of three storages behind one face."""

    def __init__(self, path: Path, storage: str, ts):
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        self.ts, self.ros1 = ts, storage == "ros1"
        if self.ros1:
            self.w = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.w = Writer2(path, version=9, storage_plugin=plugin)
        self.w.open()
        self.conns: dict[str, object] = {}

    def add(self, topic: str, msgtype: str, msgdef: str | None = None) -> None:
        if msgdef is None:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.ts)
        elif self.ros1:
            self.conns[topic] = self.w.add_connection(topic, msgtype, msgdef=msgdef, md5sum="0" * 32)
        else:
            self.conns[topic] = self.w.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01="RIHS01_" + "0" * 64
            )

    def write(self, topic: str, log_ns: int, msg: object, msgtype: str) -> None:
        raw = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        self.w.write(self.conns[topic], int(log_ns), bytes(raw))

    def write_raw(self, topic: str, log_ns: int, raw: bytes) -> None:
        self.w.write(self.conns[topic], int(log_ns), raw)

    def close(self) -> None:
        self.w.close()


class _Msgs:
    """Message constructors over a typestore (ROS 1 headers carry `seq`)."""

    def __init__(self, ts, ros1: bool):
        self.ts, self.ros1 = ts, ros1

    def T(self, name: str):
        return self.ts.types[name]

    def header(self, stamp_ns: int, frame: str):
        kw = {
            "stamp": self.T("builtin_interfaces/msg/Time")(
                sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9)
            ),
            "frame_id": frame,
        }
        if self.ros1:
            kw["seq"] = 0
        return self.T("std_msgs/msg/Header")(**kw)

    def vec(self, x: float, y: float, z: float = 0.0):
        return self.T("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))

    def pose(self, x: float, y: float, yaw: float):
        return self.T("geometry_msgs/msg/Pose")(
            position=self.T("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
            orientation=self.T("geometry_msgs/msg/Quaternion")(
                x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
            ),
        )

    def twist(self, vx: float, vy: float):
        return self.T("geometry_msgs/msg/Twist")(linear=self.vec(vx, vy), angular=self.vec(0, 0))

    def accel(self, ax: float, ay: float):
        return self.T("geometry_msgs/msg/Accel")(linear=self.vec(ax, ay), angular=self.vec(0, 0))

    def transform(self, stamp_ns: int, parent: str, child: str, x: float, y: float, yaw: float):
        return self.T("geometry_msgs/msg/TransformStamped")(
            header=self.header(stamp_ns, parent),
            child_frame_id=child,
            transform=self.T("geometry_msgs/msg/Transform")(
                translation=self.vec(x, y),
                rotation=self.T("geometry_msgs/msg/Quaternion")(
                    x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
                ),
            ),
        )


def write_bag(
    rec: Recording,
    path: Path,
    storage: str = "ros1",
    msgtype: str = "derived",
    frame: str = "map",
    humble: bool = True,
    embed: bool = True,
    topic: str | None = None,
    extra: list[tuple[str, str, str]] = (),
    empty_topics: list[tuple[str, str]] = (),
    stamp_swap: int | None = None,
) -> Path:
    """Write `rec` into a bag (see the module docstring).

    Args:
        storage: "ros1" (.bag), "sqlite3" or "mcap" (ROS 2 bag folders).
        msgtype: "derived", "autoware", "autoware_auto" (object lists) or "odometry" (one topic per vehicle).
        frame: "map", "ego", "tf" or "none".
        humble: ROS 2 only: Humble+ wire form of derived_object_msgs (False: Foxy form, distro foxy).
        embed: False writes no definitions for the object topic (ROS 2 only), so samllm's are used.
        extra: (topic, msgtype, msgdef text) of further connections with one garbage message each.
        empty_topics: (topic, msgtype key of TOPICS or "odometry") connections without messages.
        stamp_swap: log object messages k and k + 1 in swapped order (header stamps go back in log order).

    Returns:
        The bag path (a file for ROS 1, a folder for ROS 2).
    """
    ros1 = storage == "ros1"
    ts = typestore(ros1, humble)
    m = _Msgs(ts, ros1)
    w = _Writer(path, storage, ts)
    tr = rec.tracks.to_pydict()
    ag = {a["agent_id"]: a for a in rec.agents.to_pylist()}
    rate = rec.frame_rate
    frames = np.asarray(tr["frame"])
    t_of = (frames - frames.min()) / rate
    obj_frame = {"map": "map", "ego": "base_link", "tf": "radar", "none": "base_link"}[frame]
    cols = {
        k: np.asarray(v)
        for k, v in tr.items()
        if k in ("agent_id", "x", "y", "vx", "vy", "ax", "ay", "heading", "length", "width")
    }
    for name, ty, text in extra:
        w.add(name, ty, text)
    for name, key in empty_topics:
        w.add(name, "nav_msgs/msg/Odometry" if key == "odometry" else TOPICS[key][1])
    # Ego / tf streams.
    t_end = float(t_of.max())
    if frame in ("ego", "tf"):
        te = np.arange(-0.2 + ODOM_OFFSET_S, t_end + 0.2, 1.0 / ODOM_RATE)
        ex, ey, eyaw = ego_pose(te)
        if frame == "ego":
            w.add("/localization/kinematic_state", "nav_msgs/msg/Odometry")
            cov = np.zeros(36)
            for k in range(len(te)):
                stamp = STAMP0_NS + int(round(te[k] * 1e9))
                msg = m.T("nav_msgs/msg/Odometry")(
                    header=m.header(stamp, "map"),
                    child_frame_id="base_link",
                    pose=m.T("geometry_msgs/msg/PoseWithCovariance")(
                        pose=m.pose(ex[k], ey[k], eyaw[k]), covariance=cov
                    ),
                    twist=m.T("geometry_msgs/msg/TwistWithCovariance")(
                        twist=m.twist(30.0, 0.0), covariance=cov
                    ),
                )
                w.write("/localization/kinematic_state", stamp + LOG_DELAY_NS, msg, "nav_msgs/msg/Odometry")
        else:
            w.add("/tf_static", "tf2_msgs/msg/TFMessage")
            w.add("/tf", "tf2_msgs/msg/TFMessage")
            (ox, oy), oyaw = MAP_TO_ODOM
            (rx, ry), ryaw = BASE_TO_RADAR
            static = m.T("tf2_msgs/msg/TFMessage")(
                transforms=[
                    m.transform(STAMP0_NS, "map", "odom", ox, oy, oyaw),
                    m.transform(STAMP0_NS, "base_link", "radar", rx, ry, ryaw),
                ]
            )
            w.write("/tf_static", STAMP0_NS - 10**9, static, "tf2_msgs/msg/TFMessage")
            c, s = np.cos(-oyaw), np.sin(-oyaw)
            for k in range(len(te)):
                stamp = STAMP0_NS + int(round(te[k] * 1e9))
                dx, dy = ex[k] - ox, ey[k] - oy
                msg = m.T("tf2_msgs/msg/TFMessage")(
                    transforms=[
                        m.transform(
                            stamp, "odom", "base_link", c * dx - s * dy, s * dx + c * dy, eyaw[k] - oyaw
                        )
                    ]
                )
                w.write("/tf", stamp + LOG_DELAY_NS, msg, "tf2_msgs/msg/TFMessage")
    # Object positions in the object frame.
    px, py, pyaw = cols["x"], cols["y"], cols["heading"]
    pvx, pvy, pax, pay = cols["vx"], cols["vy"], cols["ax"], cols["ay"]
    if frame in ("ego", "tf", "none"):
        ex, ey, eyaw = ego_pose(t_of)
        c, s = np.cos(-eyaw), np.sin(-eyaw)
        dx, dy = px - ex, py - ey
        px, py = c * dx - s * dy, s * dx + c * dy
        pvx, pvy = c * (cols["vx"] - 30.0) - s * cols["vy"], s * (cols["vx"] - 30.0) + c * cols["vy"]
        pax, pay = c * cols["ax"] - s * cols["ay"], s * cols["ax"] + c * cols["ay"]
        pyaw = pyaw - eyaw
        if frame == "tf":
            px, py = px - BASE_TO_RADAR[0][0], py - BASE_TO_RADAR[0][1]
    if msgtype == "odometry":
        _write_odometry(w, m, rec, cols, px, py, pyaw, t_of)
        w.close()
        return path
    name, ty = TOPICS[msgtype]
    name = topic or name
    if embed:
        w.add(name, ty)
    else:
        w.add(name, ty, msgdef="")
    order = np.argsort(frames, kind="stable")
    bounds = np.flatnonzero(np.r_[True, np.diff(frames[order]) != 0, True])
    stamps = [STAMP0_NS + int(round(t_of[order[bounds[i]]] * 1e9)) for i in range(len(bounds) - 1)]
    logs = [s + LOG_DELAY_NS for s in stamps]
    if stamp_swap is not None:
        logs[stamp_swap], logs[stamp_swap + 1] = logs[stamp_swap + 1], logs[stamp_swap]
    for i in range(len(bounds) - 1):
        idx = order[bounds[i] : bounds[i + 1]]
        stamp = stamps[i]
        objs = []
        for r in idx:
            a = ag[int(cols["agent_id"][r])]
            if msgtype == "derived":
                poly = m.T("geometry_msgs/msg/Polygon")(points=[])
                kw = {"type": 1, "dimensions": np.array([cols["length"][r], cols["width"][r], 1.5])}
                if "polygon" in [f[0] for f in ts.fielddefs["shape_msgs/msg/SolidPrimitive"][1]]:
                    kw["polygon"] = poly
                objs.append(
                    m.T("derived_object_msgs/msg/Object")(
                        header=m.header(stamp, obj_frame),
                        id=int(cols["agent_id"][r]),
                        detection_level=1,
                        object_classified=True,
                        pose=m.pose(px[r], py[r], pyaw[r]),
                        twist=m.twist(pvx[r], pvy[r]),
                        accel=m.accel(pax[r], pay[r]),
                        polygon=poly,
                        shape=m.T("shape_msgs/msg/SolidPrimitive")(**kw),
                        classification=DERIVED_CLASS.get(a["class"], 0),
                        classification_certainty=255,
                        classification_age=1,
                    )
                )
            else:
                pkg = ty.split("/")[0]
                # Autoware: twist and acceleration in the object's own frame.
                c, s = np.cos(-cols["heading"][r]), np.sin(-cols["heading"][r])
                bvx, bvy = c * cols["vx"][r] - s * cols["vy"][r], s * cols["vx"][r] + c * cols["vy"][r]
                bax, bay = c * cols["ax"][r] - s * cols["ay"][r], s * cols["ax"][r] + c * cols["ay"][r]
                cov = np.zeros(36)
                uuid = np.frombuffer(int(cols["agent_id"][r]).to_bytes(16, "big"), np.uint8).copy()
                objs.append(
                    m.T(f"{pkg}/msg/TrackedObject")(
                        object_id=m.T("unique_identifier_msgs/msg/UUID")(uuid=uuid),
                        existence_probability=0.9,
                        classification=[
                            m.T(f"{pkg}/msg/ObjectClassification")(label=0, probability=0.2),
                            m.T(f"{pkg}/msg/ObjectClassification")(
                                label=AUTOWARE_CLASS.get(a["class"], 0), probability=0.8
                            ),
                        ],
                        kinematics=m.T(f"{pkg}/msg/TrackedObjectKinematics")(
                            pose_with_covariance=m.T("geometry_msgs/msg/PoseWithCovariance")(
                                pose=m.pose(px[r], py[r], pyaw[r]), covariance=cov
                            ),
                            orientation_availability=2,
                            twist_with_covariance=m.T("geometry_msgs/msg/TwistWithCovariance")(
                                twist=m.twist(bvx, bvy), covariance=cov
                            ),
                            acceleration_with_covariance=m.T("geometry_msgs/msg/AccelWithCovariance")(
                                accel=m.accel(bax, bay), covariance=cov
                            ),
                            is_stationary=False,
                        ),
                        shape=m.T(f"{pkg}/msg/Shape")(
                            type=0,
                            footprint=m.T("geometry_msgs/msg/Polygon")(points=[]),
                            dimensions=m.vec(cols["length"][r], cols["width"][r], 1.5),
                        ),
                    )
                )
        msg = m.T(ty)(header=m.header(stamp, obj_frame), objects=objs)
        w.write(name, logs[i], msg, ty)
    for name, _ty, _ in extra:
        w.write_raw(name, STAMP0_NS, b"\x00\x01\x00\x00garbage!")
    w.close()
    return path


def _write_odometry(w, m, rec, cols, px, py, pyaw, t_of) -> None:
    cov = np.zeros(36)
    for aid in np.unique(cols["agent_id"]):
        topic = f"/vehicle_{int(aid)}/odom"
        w.add(topic, "nav_msgs/msg/Odometry")
        for r in np.flatnonzero(cols["agent_id"] == aid):
            c, s = np.cos(-cols["heading"][r]), np.sin(-cols["heading"][r])
            bvx, bvy = c * cols["vx"][r] - s * cols["vy"][r], s * cols["vx"][r] + c * cols["vy"][r]
            stamp = STAMP0_NS + int(round(t_of[r] * 1e9))
            msg = m.T("nav_msgs/msg/Odometry")(
                header=m.header(stamp, "map"),
                child_frame_id=f"vehicle_{int(aid)}",
                pose=m.T("geometry_msgs/msg/PoseWithCovariance")(
                    pose=m.pose(px[r], py[r], pyaw[r]), covariance=cov
                ),
                twist=m.T("geometry_msgs/msg/TwistWithCovariance")(twist=m.twist(bvx, bvy), covariance=cov),
            )
            w.write(topic, stamp + LOG_DELAY_NS, msg, "nav_msgs/msg/Odometry")
