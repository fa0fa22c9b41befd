"""ROS 2 message definitions (``ros2msg`` text) of the types gins reads and writes.

The texts are the standard definitions without their comments. They are stored
in each MCAP schema record in the ROS 2 layout (main type, then each dependency
after a ``====`` line and ``MSG: pkg/Name``), so that ``ros2 bag``, Foxglove and
``mcap-ros2-support`` decode our files.
"""

from __future__ import annotations

DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular\n",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance\n",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\nTwist twist\n",
    "sensor_msgs/Imu": (
        "std_msgs/Header header\n"
        "geometry_msgs/Quaternion orientation\n"
        "float64[9] orientation_covariance\n"
        "geometry_msgs/Vector3 angular_velocity\n"
        "float64[9] angular_velocity_covariance\n"
        "geometry_msgs/Vector3 linear_acceleration\n"
        "float64[9] linear_acceleration_covariance\n"
    ),
    "sensor_msgs/MagneticField": (
        "std_msgs/Header header\n"
        "geometry_msgs/Vector3 magnetic_field\n"
        "float64[9] magnetic_field_covariance\n"
    ),
    "sensor_msgs/FluidPressure": (
        "std_msgs/Header header\nfloat64 fluid_pressure\nfloat64 variance\n"
    ),
    "sensor_msgs/NavSatStatus": (
        "int8 STATUS_NO_FIX = -1\nint8 STATUS_FIX = 0\nint8 STATUS_SBAS_FIX = 1\n"
        "int8 STATUS_GBAS_FIX = 2\nint8 status\n"
        "uint16 SERVICE_GPS = 1\nuint16 SERVICE_GLONASS = 2\nuint16 SERVICE_COMPASS = 4\n"
        "uint16 SERVICE_GALILEO = 8\nuint16 service\n"
    ),
    "sensor_msgs/NavSatFix": (
        "std_msgs/Header header\n"
        "NavSatStatus status\n"
        "float64 latitude\nfloat64 longitude\nfloat64 altitude\n"
        "float64[9] position_covariance\n"
        "uint8 COVARIANCE_TYPE_UNKNOWN = 0\nuint8 COVARIANCE_TYPE_APPROXIMATED = 1\n"
        "uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2\nuint8 COVARIANCE_TYPE_KNOWN = 3\n"
        "uint8 position_covariance_type\n"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\n"
        "string child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n"
    ),
}

PRIMITIVES: dict[str, str] = {
    "bool": "u1", "byte": "u1", "char": "u1", "uint8": "u1", "int8": "i1",
    "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4",
    "uint64": "<u8", "int64": "<i8", "float32": "<f4", "float64": "<f8",
}


def short_name(type_name: str) -> str:
    """``sensor_msgs/msg/Imu`` -> ``sensor_msgs/Imu``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return type_name


def long_name(type_name: str) -> str:
    """``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return type_name


def parse_fields(text: str, package: str) -> list[tuple[str, str, int | None, float]]:
    """Fields of one definition: (type, name, fixed array length or None, default).

    Constants (``int8 X = 1``) and comments are skipped; bounded or unbounded
    sequences are refused (no gins type uses them).
    """
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            raise ValueError(f"malformed field line {line[:60]!r}")
        ftype, name = parts[0], parts[1]
        if "=" in line and (len(parts) > 2 and parts[2] == "=" or "=" in name):
            continue  # constant
        count = None
        default = float(parts[2]) if len(parts) > 2 and ftype in PRIMITIVES else 0.0
        if ftype.endswith("]"):
            ftype, _, size = ftype[:-1].partition("[")
            if not size or size.startswith("<"):
                raise ValueError(f"sequence field {name!r} has no fixed layout")
            count = int(size)
        if ftype not in PRIMITIVES and ftype != "string":
            if "/" not in ftype:
                ftype = f"{package}/{ftype}"
            elif ftype.count("/") == 2:
                ftype = short_name(ftype)
        fields.append((ftype, name, count, default))
    return fields


def schema_text(type_name: str, definitions: dict[str, str] | None = None) -> str:
    """The full ``ros2msg`` schema of a type: its definition and every dependency."""
    defs = DEFINITIONS if definitions is None else definitions
    main = short_name(type_name)
    order: list[str] = []

    def visit(t: str) -> None:
        for ftype, *_ in parse_fields(defs[t], t.split("/")[0]):
            if ftype in defs and ftype not in order and ftype != main:
                order.append(ftype)
                visit(ftype)

    visit(main)
    out = defs[main]
    for dep in order:
        out += "=" * 80 + f"\nMSG: {dep}\n" + defs[dep]
    return out


def parse_schema_text(type_name: str, text: str) -> dict[str, str]:
    """Split a ``ros2msg`` schema into {short type name: definition}."""
    defs: dict[str, str] = {}
    blocks = text.split("\n" + "=" * 80 + "\n")
    defs[short_name(type_name)] = blocks[0]
    for block in blocks[1:]:
        first, _, rest = block.partition("\n")
        if first.startswith("MSG:"):
            defs[short_name(first[4:].strip())] = rest
    return defs
