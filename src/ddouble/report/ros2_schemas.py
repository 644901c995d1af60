"""The ROS 2 message definitions (``.msg`` field lists) of the bridge's topics, as text.

MCAP files with the ``ros2`` profile carry each channel's schema as its ROS 2 message
definition: the message's own fields, then every message type it uses, each after a line of
``=`` and a ``MSG: pkg/Type`` line (what ``rosbag2`` writes, without its comments).  The
fields below are those of ROS 2's ``std_msgs``, ``sensor_msgs``, ``geometry_msgs``,
``nav_msgs``, ``tf2_msgs`` and ``builtin_interfaces`` (unchanged from Foxy to Jazzy).  A
test serializes the bridge's Cyclone DDS structs and the same messages through these
definitions and checks that the bytes agree, so the live topics and the exported files
follow one definition.

No dependency: plain text.
"""

from __future__ import annotations

#: ``pkg/msg/Type`` → its fields, one ``type name`` per line (nested types fully named).
DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/msg/Bool": "bool data",
    "std_msgs/msg/MultiArrayDimension": "string label\nuint32 size\nuint32 stride",
    "std_msgs/msg/MultiArrayLayout": "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset",
    "std_msgs/msg/Float32MultiArray": "std_msgs/MultiArrayLayout layout\nfloat32[] data",
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort"
    ),
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/msg/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/msg/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/msg/TwistWithCovariance": ("geometry_msgs/Twist twist\nfloat64[36] covariance"),
    "geometry_msgs/msg/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation"
    ),
    "geometry_msgs/msg/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform"
    ),
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "nav_msgs/msg/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"
    ),
}

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_SEPARATOR = "=" * 80


def _full_name(short: str) -> str:
    """``pkg/Type`` → ``pkg/msg/Type``."""
    pkg, name = short.split("/")
    return f"{pkg}/msg/{name}"


def dependencies(type_name: str) -> list[str]:
    """The message types ``type_name`` (``pkg/msg/Type``) uses, directly or not, each once,
    in the order they are first met (depth first).

    Raises:
        KeyError: a type not in :data:`DEFINITIONS`.
    """
    seen: list[str] = []

    def visit(name: str) -> None:
        for line in DEFINITIONS[name].splitlines():
            field_type = line.split()[0].split("[")[0]
            if field_type in _PRIMITIVES:
                continue
            dep = _full_name(field_type)
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(type_name)
    return seen


def schema_text(type_name: str) -> str:
    """The ``ros2msg`` schema of ``type_name`` (``pkg/msg/Type``): its fields, then each
    type it uses after a separator and a ``MSG: pkg/Type`` line."""
    parts = [DEFINITIONS[type_name]]
    for dep in dependencies(type_name):
        pkg, _, name = dep.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {pkg}/{name}\n{DEFINITIONS[dep]}")
    return "\n".join(parts) + "\n"


__all__ = ["DEFINITIONS", "dependencies", "schema_text"]
