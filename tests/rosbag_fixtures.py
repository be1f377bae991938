"""A KITTI raw drive written as a ROS bag with rosbags' writers (rosbag2 sqlite3 / mcap, ROS 1), for the bag
tests and benchmarks/bench_rosbag.py.

The bag holds what a recording of the drive would: the Velodyne sweeps as ``sensor_msgs/PointCloud2`` (an
organised cloud with padded points and rows, NaN points filling the last row, an extra ``ring`` field),
``nav_msgs/Odometry`` of ``base_link`` at 50 Hz, offset from the LiDAR stamps (the drive's own odometry
increments composed into a trajectory, moved to ``base_link`` through a mount that ``/tf_static`` declares),
and ``sensor_msgs/NavSatFix`` fixes of the LiDAR position at the LiDAR stamps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridloc_cli.datasets import detect
from hybridloc_cli.datasets.kitti import KittiRawDataset
from hybridloc_cli.geometry.se2 import compose as se2_compose
from hybridloc_cli.geometry.se2 import inverse as se2_inverse

# where the LiDAR sits on base_link (x, y, z m; yaw rad), declared in /tf_static
MOUNT = (1.2, 0.1, 1.6, 0.03)
ODOM_RATE_HZ = 50.0
ODOM_OFFSET_S = 0.007


def se2_log(d: np.ndarray) -> np.ndarray:
    """Twist (vx·Δt, vy·Δt, ω·Δt) whose constant-twist integration is the motion ``d`` (N, 3)."""
    th = d[:, 2]
    small = np.abs(th) < 1e-9
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, th / 2.0, (1.0 - np.cos(ths)) / ths)
    det = a * a + b * b
    vx = (a * d[:, 0] + b * d[:, 1]) / det
    vy = (-b * d[:, 0] + a * d[:, 1]) / det
    return np.column_stack([vx, vy, th])


def se2_exp(v: np.ndarray) -> np.ndarray:
    th = v[:, 2]
    small = np.abs(th) < 1e-9
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, th / 2.0, (1.0 - np.cos(ths)) / ths)
    return np.column_stack([a * v[:, 0] - b * v[:, 1], b * v[:, 0] + a * v[:, 1], th])


def drive_contents(drive: Path, crs: str):
    """(scans (list of (N, 4) float32), POSIX stamps (N,), LiDAR odometry poses (N, 3), lat, lon) of a KITTI
    raw drive read by hybridloc's own loader."""
    ds = KittiRawDataset(detect(drive), None, crs, np.random.default_rng(0))
    scans = []
    for f in ds:
        scans.append(np.column_stack([f.scan.points, f.scan.intensity]).astype(np.float32))
    d = ds._odom.copy()
    d[0] = 0.0
    poses = np.zeros((len(d), 3))
    for i in range(1, len(d)):  # compose the increments (a handful of frames)
        poses[i] = se2_compose(poses[i - 1], d[i])
    return scans, np.asarray(ds.timestamps, float), poses, d, ds.track.lat, ds.track.lon


def odometry_samples(t: np.ndarray, poses: np.ndarray, d: np.ndarray):
    """Odometry times (s) at ODOM_RATE_HZ offset by ODOM_OFFSET_S, the LiDAR pose at each (constant twist
    between frames) and the twist (LiDAR frame)."""
    tau = np.arange(t[0] + ODOM_OFFSET_S, t[-1], 1.0 / ODOM_RATE_HZ)
    k = np.clip(np.searchsorted(t, tau, side="right"), 1, len(t) - 1)
    dt = t[k] - t[k - 1]
    s = (tau - t[k - 1]) / dt
    xi = se2_log(d[k])
    p = se2_compose(poses[k - 1], se2_exp(xi * s[:, None]))
    return tau, p, xi / dt[:, None]


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def write_bag(
    drive: Path,
    out: Path,
    crs: str,
    storage: str = "sqlite3",
    *,
    odom: bool = True,
    gnss: bool = True,
    lidar_topic: str = "/velodyne_points",
    extra_lidar_topic: str | None = None,
    fields: str = "xyz",
    bigendian: bool = False,
    rows: int = 4,
    compression: str | None = None,
) -> Path:
    """Write the drive as a bag (``storage``: sqlite3, mcap or ros1; ``out`` is the rosbag2 directory or the
    .bag file). ``fields="abc"`` writes clouds without x / y / z. ``compression`` (rosbag2 only): ``"message"``
    (each message zstd-compressed), ``"file"`` (the storage file compressed whole) or ``"storage"`` (mcap:
    zstd-compressed chunks), rosbags' ``CompressionMode``s."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # the noetic store lacks tf2_msgs
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = ts.types
    scans, t, poses, d, lat, lon = drive_contents(drive, crs)
    Header = T["std_msgs/msg/Header"]
    Time = T["builtin_interfaces/msg/Time"]
    PF = T["sensor_msgs/msg/PointField"]

    def header(tt: float, frame: str):
        ns = _ns(tt)
        kw = {"seq": 0} if ros1 else {}
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame, **kw)

    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(out)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(out, version=9, storage_plugin=plugin)
        if compression:
            from rosbags.rosbag2 import CompressionFormat, CompressionMode

            writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    order = ">" if bigendian else "<"
    ftype, fsize = ("f8", 8) if bigendian else ("f4", 4)
    names = ("x", "y", "z") if fields == "xyz" else tuple(fields)
    # x y z (padding) intensity ring (padding): offsets 0, fsize, 2 fsize, 4 fsize, 5 fsize
    step = 5 * fsize + 4
    layout = np.dtype(
        {
            "names": [*names, "intensity", "ring"],
            "formats": [order + ftype] * 3 + [order + "f4", order + "u2"],
            "offsets": [0, fsize, 2 * fsize, 4 * fsize, 5 * fsize],
            "itemsize": step,
        }
    )
    pf = [
        PF(name=n, offset=o, datatype=8 if ftype == "f8" else 7, count=1)
        for n, o in zip(names, (0, fsize, 2 * fsize), strict=True)
    ]
    pf += [
        PF(name="intensity", offset=4 * fsize, datatype=7, count=1),
        PF(name="ring", offset=5 * fsize, datatype=4, count=1),
    ]
    msgs: list[tuple[int, str, object, str]] = []
    PC2 = T["sensor_msgs/msg/PointCloud2"]
    for i, s in enumerate(scans):
        width = -(-len(s) // rows)
        arr = np.zeros(rows * width, dtype=layout)
        for j, n in enumerate(names):
            arr[n][: len(s)] = s[:, j]
            arr[n][len(s) :] = np.nan
        arr["intensity"][: len(s)] = s[:, 3]
        arr["ring"] = np.arange(rows * width) % 64
        row_bytes = width * step
        row_step = row_bytes + 8
        buf = np.zeros((rows, row_step), dtype=np.uint8)
        buf[:, :row_bytes] = arr.view(np.uint8).reshape(rows, row_bytes)
        msg = PC2(
            header=header(t[i], "velo_link"),
            height=rows,
            width=width,
            fields=pf,
            is_bigendian=bigendian,
            point_step=step,
            row_step=row_step,
            data=buf.ravel(),
            is_dense=False,
        )
        msgs.append((_ns(t[i]) + 2_000_000, lidar_topic, msg, PC2.__msgtype__))
        if extra_lidar_topic:
            msgs.append((_ns(t[i]) + 3_000_000, extra_lidar_topic, msg, PC2.__msgtype__))
    if odom:
        Odom = T["nav_msgs/msg/Odometry"]
        G = {
            k: T[f"geometry_msgs/msg/{k}"]
            for k in (
                "Pose",
                "PoseWithCovariance",
                "Point",
                "Quaternion",
                "Twist",
                "TwistWithCovariance",
                "Vector3",
                "Transform",
                "TransformStamped",
            )
        }
        tau, p_lidar, tw = odometry_samples(t, poses, d)
        mount = np.array([MOUNT[0], MOUNT[1], MOUNT[3]])
        p_base = se2_compose(p_lidar, se2_inverse(mount))
        for k in range(len(tau)):
            q = G["Quaternion"](x=0.0, y=0.0, z=float(np.sin(p_base[k, 2] / 2)), w=float(np.cos(p_base[k, 2] / 2)))
            pose = G["PoseWithCovariance"](
                pose=G["Pose"](position=G["Point"](x=float(p_base[k, 0]), y=float(p_base[k, 1]), z=0.0), orientation=q),
                covariance=np.zeros(36),
            )
            twist = G["TwistWithCovariance"](
                twist=G["Twist"](
                    linear=G["Vector3"](x=float(tw[k, 0]), y=float(tw[k, 1]), z=0.0),
                    angular=G["Vector3"](x=0.0, y=0.0, z=float(tw[k, 2])),
                ),
                covariance=np.zeros(36),
            )
            m = Odom(header=header(tau[k], "odom"), child_frame_id="base_link", pose=pose, twist=twist)
            msgs.append((_ns(tau[k]) + 1_000_000, "/odom", m, Odom.__msgtype__))
        TF = T["tf2_msgs/msg/TFMessage"]
        qm = G["Quaternion"](x=0.0, y=0.0, z=float(np.sin(MOUNT[3] / 2)), w=float(np.cos(MOUNT[3] / 2)))
        tr = G["TransformStamped"](
            header=header(t[0], "base_link"),
            child_frame_id="velo_link",
            transform=G["Transform"](translation=G["Vector3"](x=MOUNT[0], y=MOUNT[1], z=MOUNT[2]), rotation=qm),
        )
        msgs.append((_ns(t[0]) - 1_000_000, "/tf_static", TF(transforms=[tr]), TF.__msgtype__))
    if gnss:
        Fix = T["sensor_msgs/msg/NavSatFix"]
        St = T["sensor_msgs/msg/NavSatStatus"]
        for i in range(len(t)):
            m = Fix(
                header=header(t[i], "gps"),
                status=St(status=0, service=1),
                latitude=float(lat[i]),
                longitude=float(lon[i]),
                altitude=100.0,
                position_covariance=np.zeros(9),
                position_covariance_type=0,
            )
            msgs.append((_ns(t[i]) + 500_000, "/fix", m, Fix.__msgtype__))
    msgs.sort(key=lambda m: m[0])
    with writer:
        conns = {}
        for _, topic, _, mtype in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, mtype, typestore=ts)
        for stamp, topic, m, mtype in msgs:
            writer.write(conns[topic], stamp, ser(m, mtype))
    return out
