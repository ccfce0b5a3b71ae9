"""ROS 2 bags in MCAP storage written by `rosbags` (not by pedcast), with the four message
types pedcast reads, and the same tracks as a CSV. spencer's and people_msgs' types are
registered from their .msg text, as a user without their packages would."""

import math
import shutil
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

TRACKED_PERSON = """uint64 track_id
bool is_occluded
bool is_matched
uint64 detection_id
builtin_interfaces/Duration age
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
"""
TRACKED_PERSONS = """std_msgs/Header header
TrackedPerson[] tracks
"""
PERSON = """string name
geometry_msgs/Point position
geometry_msgs/Point velocity
float64 reliability
string[] tagnames
string[] tags
"""
PEOPLE = """std_msgs/Header header
Person[] people
"""

TYPES = {
    "spencer": "spencer_tracking_msgs/msg/TrackedPersons",
    "people": "people_msgs/msg/People",
    "poses": "geometry_msgs/msg/PoseArray",
    "markers": "visualization_msgs/msg/MarkerArray",
}

# A stamp in the range a robot's clock gives (seconds since 1970).
EPOCH = 1_700_000_000


def typestore():
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for text, name in [
        (TRACKED_PERSON, "spencer_tracking_msgs/msg/TrackedPerson"),
        (TRACKED_PERSONS, "spencer_tracking_msgs/msg/TrackedPersons"),
        (PERSON, "people_msgs/msg/Person"),
        (PEOPLE, "people_msgs/msg/People"),
    ]:
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def walkers(seconds=12.0, hz=10.0, people=3):
    """Per message: (sec, nanosec, [(id, x, y)]); person i walks from 1.5 s * i on and
    the last one leaves 2 s early, so that messages hold different people. PoseArray
    ids are places, so `same_people` keeps everyone in every message."""
    out = []
    n = int(seconds * hz)
    for k in range(n):
        ns = int(round(k * 1e9 / hz))
        sec, nanosec = EPOCH + ns // 1_000_000_000, ns % 1_000_000_000
        t = k / hz
        here = []
        for i in range(people):
            start = 1.5 * i
            if t < start or (i == people - 1 and t > seconds - 2.0):
                continue
            u = t - start
            here.append((str(10 + i), 1.0 + 1.2 * u + 0.3 * math.sin(0.7 * u + i), 2.0 * i + 0.1 * u * u))
        out.append((sec, nanosec, here))
    return out


def everyone(messages):
    """The messages with only the people present in every one (for PoseArray)."""
    ids = set.intersection(*(set(p[0] for p in people) for _, _, people in messages))
    return [(s, n, [p for p in people if p[0] in ids]) for s, n, people in messages]


def write_csv(path, messages):
    """The same tracks as a CSV: t as `sec + nanosec * 1e-9` (what pedcast computes from
    a stamp), repr so that it reads back to the same double."""
    with open(path, "w") as f:
        f.write("id,t,x,y\n")
        for sec, nanosec, people in messages:
            for pid, x, y in people:
                f.write(f"{pid},{sec + nanosec * 1e-9!r},{x!r},{y!r}\n")


def message(ts, kind, sec, nanosec, people, frame="map"):
    t = ts.types
    Time = t["builtin_interfaces/msg/Time"]
    Header = t["std_msgs/msg/Header"]
    Point = t["geometry_msgs/msg/Point"]
    Quaternion = t["geometry_msgs/msg/Quaternion"]
    Pose = t["geometry_msgs/msg/Pose"]
    import numpy as np

    header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)

    def pose(x, y):
        return Pose(position=Point(x=x, y=y, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

    if kind == "spencer":
        PWC = t["geometry_msgs/msg/PoseWithCovariance"]
        TWC = t["geometry_msgs/msg/TwistWithCovariance"]
        Twist = t["geometry_msgs/msg/Twist"]
        V3 = t["geometry_msgs/msg/Vector3"]
        Duration = t["builtin_interfaces/msg/Duration"]
        TP = t["spencer_tracking_msgs/msg/TrackedPerson"]
        tracks = [
            TP(
                track_id=int(pid),
                is_occluded=False,
                is_matched=True,
                detection_id=0,
                age=Duration(sec=0, nanosec=0),
                pose=PWC(pose=pose(x, y), covariance=np.zeros(36)),
                twist=TWC(twist=Twist(linear=V3(x=0.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)),
            )
            for pid, x, y in people
        ]
        return t[TYPES["spencer"]](header=header, tracks=tracks)
    if kind == "people":
        P = t["people_msgs/msg/Person"]
        people = [
            P(name=pid, position=Point(x=x, y=y, z=0.0), velocity=Point(x=0.0, y=0.0, z=0.0), reliability=1.0, tagnames=[], tags=[])
            for pid, x, y in people
        ]
        return t[TYPES["people"]](header=header, people=people)
    if kind == "poses":
        return t[TYPES["poses"]](header=header, poses=[pose(x, y) for _, x, y in people])
    if kind == "markers":
        M = t["visualization_msgs/msg/Marker"]
        V3 = t["geometry_msgs/msg/Vector3"]
        Color = t["std_msgs/msg/ColorRGBA"]
        Duration = t["builtin_interfaces/msg/Duration"]
        UV = t["visualization_msgs/msg/UVCoordinate"] if "visualization_msgs/msg/UVCoordinate" in t else None
        Mesh = t["visualization_msgs/msg/MeshFile"] if "visualization_msgs/msg/MeshFile" in t else None
        fields = M.__dataclass_fields__

        def marker(pid, x, y, ns, action=0):
            kw = dict(
                header=header, ns=ns, id=int(pid), type=3, action=action, pose=pose(x, y),
                scale=V3(x=0.5, y=0.5, z=1.8), color=Color(r=1.0, g=0.0, b=0.0, a=1.0),
                lifetime=Duration(sec=0, nanosec=0), frame_locked=False, points=[], colors=[],
                text="", mesh_resource="", mesh_use_embedded_materials=False,
            )
            if "texture_resource" in fields:
                kw.update(texture_resource="", texture=t["sensor_msgs/msg/CompressedImage"](
                    header=header, format="", data=np.zeros(0, dtype=np.uint8)), uv_coordinates=[])
            if "mesh_file" in fields:
                kw.update(mesh_file=Mesh(filename="", data=np.zeros(0, dtype=np.uint8)))
            return M(**kw)

        # A label marker of the same id after each body (the first counts), and a
        # deletion that must be skipped.
        markers = []
        for pid, x, y in people:
            markers.append(marker(pid, x, y, "bodies"))
            markers.append(marker(pid, x + 5.0, y, "labels"))
        markers.append(marker("99", 0.0, 0.0, "bodies", action=2))
        return t[TYPES["markers"]](markers=markers)
    raise ValueError(kind)


def write_bag(folder, kind, messages, topic="/people", extra_topics=(), frames=None, ts=None):
    """Writes a ROS 2 bag (MCAP storage) at `folder`; log time = the stamp. `frames`
    gives each message's frame_id (default map). `extra_topics`: (topic, kind) pairs
    written with the same messages (a second candidate topic)."""
    ts = ts or typestore()
    folder = Path(folder)
    shutil.rmtree(folder, ignore_errors=True)
    with Writer(folder, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = [(w.add_connection(topic, TYPES[kind], typestore=ts), kind)]
        for other, other_kind in extra_topics:
            conns.append((w.add_connection(other, TYPES[other_kind], typestore=ts), other_kind))
        for i, (sec, nanosec, people) in enumerate(messages):
            frame = frames[i] if frames else "map"
            for conn, k in conns:
                msg = message(ts, k, sec, nanosec, people, frame)
                w.write(conn, sec * 1_000_000_000 + nanosec, ts.serialize_cdr(msg, conn.msgtype))
    return folder
