"""ROS 2 message definitions (text .msg with dependencies, as rosbag2 stores them) for the MCAP writer."""

_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_SEP = "=" * 80 + "\n"


def _join(main: str, *deps: str) -> str:
    return main + "".join(_SEP + d for d in deps)


MSGDEFS = {
    "sensor_msgs/msg/CompressedImage": _join(
        "std_msgs/Header header\nstring format\nuint8[] data\n", _HEADER, _TIME
    ),
    "sensor_msgs/msg/CameraInfo": _join(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] "
        "d\nfloat64[9] k\n"
        "float64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        _HEADER,
        _TIME,
        "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 "
        "width\nbool do_rectify\n",
    ),
    "geometry_msgs/msg/PoseStamped": _join(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        _HEADER,
        _TIME,
        "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
        "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
    "sensor_msgs/msg/JointState": _join(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        _HEADER,
        _TIME,
    ),
    "std_msgs/msg/String": "string data\n",
    "tf2_msgs/msg/TFMessage": _join(
        "geometry_msgs/TransformStamped[] transforms\n",
        "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/Transform transform\n",
        _HEADER,
        _TIME,
        "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
}


def header(stamp_ns: int, frame_id: str) -> dict:
    return {
        "stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
        "frame_id": frame_id,
    }


def pose_stamped(stamp_ns: int, pos, quat_wxyz, frame_id: str = "world") -> dict:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return {
        "header": header(stamp_ns, frame_id),
        "pose": {
            "position": {"x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2])},
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
    }


def static_transform(stamp_ns: int, parent: str, child: str, T_parent_child) -> dict:
    """A geometry_msgs/TransformStamped: the pose of frame `child` in frame `parent` (4x4)."""
    from scipy.spatial.transform import Rotation

    T = [[float(v) for v in row] for row in T_parent_child]
    x, y, z, w = Rotation.from_matrix([row[:3] for row in T[:3]]).as_quat()
    return {
        "header": header(stamp_ns, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": T[0][3], "y": T[1][3], "z": T[2][3]},
            "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
        },
    }
