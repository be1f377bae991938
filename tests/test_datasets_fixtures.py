"""Writers of tiny KITTI raw / odometry layouts for the dataset tests, an independent geodesy of the LiDAR
truth (pyproj.Geod + numeric grid directions, no convergence/scale-factor formulas), and a check that
pykitti itself reads the fixtures."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pykitti
import pykitti.utils
from pyproj import Geod, Transformer

# KITTI's 2011_09_26 IMU→Velodyne calibration: lever arm ~0.81 m back, 0.32 m left, 0.80 m down,
# small rotation
T_VELO_IMU = np.array(
    [
        [9.999976e-01, 7.553071e-04, -2.035826e-03, -8.086759e-01],
        [-7.854027e-04, 9.998898e-01, -1.482298e-02, 3.195559e-01],
        [2.024406e-03, 1.482454e-02, 9.998881e-01, -7.997231e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)

_P_RECT = {
    "00": (7.215377e02, 6.095593e02, 0.0, 1.728540e02, 0.0, 0.0),
    "01": (7.215377e02, 6.095593e02, -3.875744e02, 1.728540e02, 0.0, 0.0),
    "02": (7.215377e02, 6.095593e02, 4.485728e01, 1.728540e02, 2.163791e-01, 2.745884e-03),
    "03": (7.215377e02, 6.095593e02, -3.395242e02, 1.728540e02, 2.199936e00, 2.729905e-03),
}


def _cam_to_cam() -> str:
    """calib_cam_to_cam.txt with KITTI 2011_09_26's rectified projections and identity-like rectifications."""
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for cam, (f, cx, tx, cy, ty, tz) in _P_RECT.items():
        P = [f, 0.0, cx, tx, 0.0, f, cy, ty, 0.0, 0.0, 1.0, tz]
        lines.append(f"P_rect_{cam}: " + " ".join(f"{x:.6e}" for x in P))
        lines.append(f"R_rect_{cam}: " + " ".join(f"{x:.6e}" for x in np.eye(3).ravel()))
    return "\n".join(lines) + "\n"


_VELO_TO_CAM_R = [
    7.533745e-03,
    -9.999714e-01,
    -6.166020e-04,
    1.480249e-02,
    7.280733e-04,
    -9.998902e-01,
    9.998621e-01,
    7.523790e-03,
    1.480755e-02,
]


def _velo_to_cam() -> str:
    return (
        "calib_time: 15-Mar-2012 11:37:16\nR: "
        + " ".join(f"{x:.6e}" for x in _VELO_TO_CAM_R)
        + "\nT: -4.069766e-03 -7.631618e-02 -2.717806e-01\n"
    )


# seq 00's Tr (Velodyne → cam0), PROVENANCE of kitti_odometry_seq00_drive0027
TR_00 = [
    float(x)
    for x in (
        "4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 -7.210626507497e-03 "
        "8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 9.999738645903e-01 4.859485810390e-04 "
        "-7.206933692422e-03 -2.921968648686e-01"
    ).split()
]

OXTS_NAMES = pykitti.utils.OxtsPacket._fields
START = dt.datetime(2011, 9, 26, 13, 2, 25, 964389)


def oxts_rows(
    n: int, *, lat0=48.98, lon0=8.39, alt0=115.0, yaw0=0.3, v=10.0, w=0.2, dt_s=0.1, roll=0.0, pitch=0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 30) OXTS rows of an IMU driving a constant-twist arc (speed ``v`` m/s, yaw rate ``w`` rad/s), and
    the (n,) times (s). Positions are placed with pyproj.Geod from (lat0, lon0) along the exact arc."""
    t = np.arange(n) * dt_s
    yaw = yaw0 + w * t
    # exact arc in east/north metres
    if abs(w) > 0:
        e = v / w * (np.sin(yaw) - np.sin(yaw0))
        nn = -v / w * (np.cos(yaw) - np.cos(yaw0))
    else:
        e, nn = v * t * np.cos(yaw0), v * t * np.sin(yaw0)
    geod = Geod(ellps="WGS84")
    az = np.degrees(np.arctan2(e, nn))
    lon, lat, _ = geod.fwd(np.full(n, lon0), np.full(n, lat0), az, np.hypot(e, nn))
    rows = np.zeros((n, 30))
    f = {k: i for i, k in enumerate(OXTS_NAMES)}
    rows[:, f["lat"]], rows[:, f["lon"]], rows[:, f["alt"]] = lat, lon, alt0
    rows[:, f["roll"]], rows[:, f["pitch"]], rows[:, f["yaw"]] = roll, pitch, yaw
    rows[:, f["vf"]], rows[:, f["vl"]], rows[:, f["wu"]] = v, 0.0, w
    rows[:, f["vn"]], rows[:, f["ve"]] = v * np.sin(yaw), v * np.cos(yaw)
    rows[:, f["navstat"]], rows[:, f["numsats"]], rows[:, f["posmode"]] = 4, 10, 4
    rows[:, f["velmode"]], rows[:, f["orimode"]] = 4, 6
    return rows, t


def _fmt_oxts(row: np.ndarray) -> str:
    return " ".join([repr(float(x)) for x in row[:25]] + [str(int(x)) for x in row[25:]])


def write_kitti_raw(
    root: Path,
    rows: np.ndarray,
    times: np.ndarray,
    *,
    date="2011_09_26",
    drive="0001",
    T_velo_imu=T_VELO_IMU,
    points: list[np.ndarray] | None = None,
) -> Path:
    """Write a KITTI raw synced drive under ``root``; returns the drive directory."""
    day = Path(root) / date
    d = day / f"{date}_drive_{drive}_sync"
    (d / "velodyne_points" / "data").mkdir(parents=True)
    (d / "oxts" / "data").mkdir(parents=True)
    R, T = T_velo_imu[:3, :3], T_velo_imu[:3, 3]
    (day / "calib_imu_to_velo.txt").write_text(
        "calib_time: 25-May-2012 16:47:16\nR: "
        + " ".join(f"{x:.6e}" for x in R.ravel())
        + "\nT: "
        + " ".join(f"{x:.6e}" for x in T)
        + "\n"
    )
    (day / "calib_velo_to_cam.txt").write_text(_velo_to_cam())
    (day / "calib_cam_to_cam.txt").write_text(_cam_to_cam())
    stamps = []
    rng = np.random.default_rng(7)
    for i, (row, t) in enumerate(zip(rows, times, strict=True)):
        (d / "oxts" / "data" / f"{i:010d}.txt").write_text(_fmt_oxts(row) + "\n")
        pts = points[i] if points is not None else rng.uniform(-20, 20, (50 + i, 4)).astype(np.float32)
        pts.astype("<f4").tofile(d / "velodyne_points" / "data" / f"{i:010d}.bin")
        ts = START + dt.timedelta(seconds=float(t))
        stamps.append(ts.strftime("%Y-%m-%d %H:%M:%S.%f") + "123")
    (d / "oxts" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    for name in ("timestamps.txt", "timestamps_start.txt", "timestamps_end.txt"):
        (d / "velodyne_points" / name).write_text("\n".join(stamps) + "\n")
    (d / "oxts" / "dataformat.txt").write_text("\n".join(f"{k}: field" for k in OXTS_NAMES) + "\n")
    return d


def independent_lidar_truth(rows: np.ndarray, T_velo_imu: np.ndarray, crs: str) -> np.ndarray:
    """(N, 6) easting, northing, grid yaw, lat, lon, alt of the LiDAR computed the long way: pykitti's OXTS
    rotation, the lever arm walked with pyproj.Geod, the grid yaw from projecting a point 1 m ahead."""
    geod = Geod(ellps="WGS84")
    tf = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    T_imu_velo = np.linalg.inv(T_velo_imu)
    out = []
    for row in rows:
        pk = pykitti.utils.OxtsPacket(*row[:25], *[int(x) for x in row[25:]])
        R, _ = pykitti.utils.pose_from_oxts_packet(pk, 1.0)
        d = R @ T_imu_velo[:3, 3]
        lon2, lat2, _ = geod.fwd(
            pk.lon, pk.lat, np.degrees(np.arctan2(d[0], d[1])), float(np.hypot(d[0], d[1]))
        )
        x, y = tf.transform(lon2, lat2)
        fwd = R @ T_imu_velo[:3, :3] @ np.array([1.0, 0.0, 0.0])
        heading = np.arctan2(fwd[1], fwd[0])
        lon3, lat3, _ = geod.fwd(lon2, lat2, 90.0 - np.degrees(heading), 1.0)
        x3, y3 = tf.transform(lon3, lat3)
        out.append([x, y, np.arctan2(y3 - y, x3 - x), lat2, lon2, pk.alt + d[2]])
    return np.array(out)


def write_kitti_odometry(
    root: Path,
    poses: np.ndarray,
    *,
    layout="standard",
    tr=TR_00,
    with_tr=True,
    poses_name="00.txt",
    n_scans: int | None = None,
    time_prefix=False,
) -> Path:
    """Write a KITTI odometry sequence (``standard``: root/sequences/00 + root/poses/00.txt; ``flat``: root
    holds everything); returns the sequence directory."""
    n = len(poses)
    seq = Path(root) / "sequences" / "00" if layout == "standard" else Path(root)
    (seq / "velodyne").mkdir(parents=True)
    rng = np.random.default_rng(3)
    for i in range(n if n_scans is None else n_scans):
        rng.uniform(-30, 30, (40 + i, 4)).astype("<f4").tofile(seq / "velodyne" / f"{i:06d}.bin")
    times = np.arange(n) * 0.1036
    (seq / "times.txt").write_text("".join(f"{t:e}\n" for t in times))
    p = " ".join(["7.188560000000e+02"] + ["0.000000000000e+00"] * 11)
    lines = [f"P{j}: {p}" for j in range(4)]
    if with_tr:
        lines.append("Tr: " + " ".join(f"{x:.12e}" for x in tr))
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    pose_dir = Path(root) / "poses" if layout == "standard" else seq
    pose_dir.mkdir(parents=True, exist_ok=True)
    text = ""
    for t, P in zip(times, poses, strict=True):
        nums = " ".join(f"{x:.12e}" for x in P[:3].ravel())
        text += (f"{t:e} " if time_prefix else "") + nums + "\n"
    (pose_dir / poses_name).write_text(text)
    return seq


def car_poses_cam0(n: int, step=0.9, turn=0.05) -> np.ndarray:
    """(n, 4, 4) cam0 poses (x right, y down, z forward) of a car turning left on a slight slope."""
    out = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.arange(n) * turn  # left turn = rotation about −y (cam y is down)
    x = np.zeros(n)
    z = np.zeros(n)
    for i in range(1, n):
        x[i] = x[i - 1] - step * np.sin(yaw[i - 1])
        z[i] = z[i - 1] + step * np.cos(yaw[i - 1])
    c, s = np.cos(yaw), np.sin(yaw)
    out[:, 0, 0], out[:, 0, 2], out[:, 2, 0], out[:, 2, 2] = c, -s, s, c
    out[:, 0, 3], out[:, 1, 3], out[:, 2, 3] = x, -0.01 * np.arange(n), z
    return out


# ---- the fixtures are what pykitti reads


def test_pykitti_reads_the_raw_fixture(tmp_path):
    rows, t = oxts_rows(3)
    d = write_kitti_raw(tmp_path, rows, t)
    raw = pykitti.raw(str(tmp_path), "2011_09_26", "0001")
    assert len(raw) == 3 and len(raw.velo_files) == 3
    assert np.allclose(raw.calib.T_velo_imu, T_VELO_IMU, atol=1e-9)
    assert raw.oxts[2].packet.yaw == rows[2, 5]
    assert abs((raw.timestamps[1] - raw.timestamps[0]).total_seconds() - 0.1) < 1e-6
    assert raw.get_velo(1).shape == (51, 4)
    assert d.name == "2011_09_26_drive_0001_sync"


def test_pykitti_reads_the_odometry_fixture(tmp_path):
    poses = car_poses_cam0(4)
    write_kitti_odometry(tmp_path, poses)
    seq = pykitti.odometry(str(tmp_path), "00")
    assert len(seq.velo_files) == 4 and len(seq.poses) == 4
    assert np.allclose(seq.poses[3], poses[3], atol=1e-9)
