"""ROS bags as datasets: a simulated drive written as rosbag2 (sqlite3, mcap) and ROS 1 gives the frames,
estimates and sets of its KITTI-raw copy; PointCloud2 decoding against a per-point reference; priors by time
and from NavSatFix; LaserScan; bad bags as one-line errors; timestamps on the dataset's clock."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import shapely
from cli_helpers import run_cli
from rosbag_fixtures import MOUNT, write_bag

from hybridloc_cli.config import build_config
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.datasets import detect, open_dataset
from hybridloc_cli.datasets.priors import read_priors
from hybridloc_cli.datasets.rosbag import (
    _FEW_RUNS,
    _drop_points,
    match_priors,
    parse_topics,
    pointcloud2_arrays,
    raw_header_stamp_ns,
)
from hybridloc_cli.errors import ConfigError, DatasetError
from hybridloc_cli.evaluation.runner import run
from hybridloc_cli.simulation import simulate
from hybridloc_cli.types import wrap_angle

CRS = "EPSG:32632"
FRAMES = 6


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A simulated 6-frame drive (scenario dir, KITTI raw inside) and its bags."""
    cfg = SimulationConfig.model_validate(
        {"frames": FRAMES, "seed": 3, "city": {"blocks_x": 2, "blocks_y": 2}, "map_error": {"model": "osm"}}
    )
    sc = simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")
    raw = sc / "2011_09_26" / "2011_09_26_drive_0001_sync"
    bags = tmp_path_factory.mktemp("bags")
    paths = {
        "sqlite3": write_bag(raw, bags / "drive_sqlite3", CRS, "sqlite3"),
        "mcap": write_bag(raw, bags / "drive_mcap", CRS, "mcap"),
        "ros1": write_bag(raw, bags / "drive.bag", CRS, "ros1", bigendian=True, rows=3),
    }
    return SimpleNamespace(sc=sc, raw=raw, bags=paths, tmp=tmp_path_factory.mktemp("runs"))


_cli = run_cli


def _one_line_error(code, err):
    assert code == 1, err
    assert err.startswith("Error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _cfg(drive, **extra):
    return build_config({"sensor": {"profile": "hdl64"}, "prior": {"path": str(drive.sc / "priors.csv")}, **extra})


# ------------------------------------------------------------------------------------------ the loader
@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_bag_frames_are_the_kitti_frames(drive, storage):
    kitti = open_dataset(detect(drive.raw), _cfg(drive), CRS, np.random.default_rng(0))
    bag = open_dataset(detect(drive.bags[storage]), _cfg(drive), CRS, np.random.default_rng(0))
    assert bag.kind == "rosbag" and bag.clock == "posix"
    assert bag.provides == frozenset({"scan", "odometry", "prior"})
    assert len(bag) == len(kitti) == FRAMES
    np.testing.assert_allclose(bag.timestamps, kitti.timestamps, rtol=0, atol=1e-6)
    for i in [0, 3, 1, 2, 5, 4]:  # out of order: the bag is re-read from the message's record time
        a, b = bag[i], kitti[i]
        # organised cloud, padded points and rows, NaN filler points dropped, (ros1) big-endian float64
        np.testing.assert_array_equal(a.scan.points, b.scan.points)
        np.testing.assert_array_equal(a.scan.intensity, b.scan.intensity)
        assert a.prior == b.prior  # matched by timestamp_s, the same rows the KITTI loader takes by frame
        if i == 0:
            assert a.odometry is None
        else:
            # base_link odometry at 50 Hz, 7 ms off the LiDAR stamps, through /tf_static: within 1 mm, 0.01°
            np.testing.assert_allclose(a.odometry.delta[:2], b.odometry.delta[:2], atol=1e-3)
            assert abs(wrap_angle(a.odometry.delta[2] - b.odometry.delta[2])) < 2e-4


def _rosbags_lidar_messages(bag) -> list[tuple[int, bytes]]:
    """(record time, bytes) of the LiDAR messages as a plain rosbags ``AnyReader`` yields them (no memory map,
    whole chunks)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([detect(bag).extra["source"]], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        conns = [c for c in r.connections if c.topic == "/velodyne_points"]
        return [(int(t), bytes(raw)) for _, t, raw in r.messages(connections=conns)]


# frames in order, then out of order (a fresh rosbags stream each time), the same frame twice
_READ_ORDER = [*range(FRAMES), 3, 1, 5, 0, 4, 4, 2]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("layout", ["directory", "file"])
def test_frame_reads_are_byte_identical_to_rosbags(drive, storage, layout):
    """The reader's own reading of frames — MCAP payloads straight from their place in the file, sqlite3 blobs
    through a memory map into its buffer — yields exactly the messages (bytes, connection, order) a plain
    rosbags reader does."""
    from hybridloc_cli.datasets.rosbag import SQLITE_MMAP_BYTES, _McapFrames, _sqlite_storages, _SqliteFrames

    bag = drive.bags[storage]
    if layout == "file":
        (bag,) = bag.glob("*.mcap" if storage == "mcap" else "*.db3")
    ref = _rosbags_lidar_messages(bag)
    assert len(ref) == FRAMES
    ds = open_dataset(detect(bag), _cfg(drive), CRS, np.random.default_rng(0))
    assert isinstance(ds._fast, _McapFrames if storage == "mcap" else _SqliteFrames)
    if storage == "sqlite3":
        storages = _sqlite_storages(ds._reader)
        assert len(storages) == 1
        assert list(storages[0].dbconn.execute("PRAGMA mmap_size")) == [(SQLITE_MMAP_BYTES,)]
    for i in _READ_ORDER:
        conn, raw = ds._raw(i)
        assert conn.topic == "/velodyne_points" and bytes(raw) == ref[i][1], i
    assert ds._fast is not None  # no read fell back


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_read_that_finds_something_unexpected_falls_back_to_rosbags(drive, storage):
    """A frame whose record is not where the index said (mcap: the entry points at another frame's record;
    sqlite3: at a row that does not exist) is read through rosbags, and so are all later frames."""
    ref = _rosbags_lidar_messages(drive.bags[storage])
    ds = open_dataset(detect(drive.bags[storage]), _cfg(drive), CRS, np.random.default_rng(0))
    assert ds._fast is not None
    if storage == "mcap":
        ds._fast.records[3] = ds._fast.records[2]
    else:
        ds._fast.rowids[3] = 10**9
    for i in range(FRAMES):
        assert bytes(ds._raw(i)[1]) == ref[i][1], i
    assert ds._fast is None


@pytest.mark.parametrize(
    "storage,compression",
    [("mcap", "message"), ("mcap", "file"), ("mcap", "storage"), ("sqlite3", "message"), ("sqlite3", "file")],
)
def test_compressed_bags_are_read_through_rosbags(drive, tmp_path, storage, compression):
    """rosbag2 compression (per message, per file, mcap's compressed chunks): the frames are read through
    rosbags, and equal the uncompressed bag's messages and the KITTI-raw copy's points."""
    bag = write_bag(drive.raw, tmp_path / f"drive_{storage}_{compression}", CRS, storage, compression=compression)
    if compression == "file":
        assert next(bag.glob("*.zstd"))
    ref = _rosbags_lidar_messages(drive.bags[storage])
    ds = open_dataset(detect(bag), _cfg(drive), CRS, np.random.default_rng(0))
    kitti = open_dataset(detect(drive.raw), _cfg(drive), CRS, np.random.default_rng(0))
    assert ds._fast is None and len(ds) == FRAMES
    for i in _READ_ORDER:
        np.testing.assert_array_equal(ds[i].scan.points, kitti[i].scan.points)
        assert bytes(ds._raw(i)[1]) == ref[i][1], i


def test_navsat_priors_have_the_declared_radii(drive):
    cfg = build_config({"sensor": {"profile": "hdl64"}, "prior": {"pos_radius_m": 4.0, "yaw_radius_deg": 10.0}})
    bag = open_dataset(detect(drive.bags["sqlite3"]), cfg, CRS, np.random.default_rng(0))
    truth = pd.read_csv(drive.sc / "truth.csv")
    for i in range(len(bag)):
        p = bag[i].prior
        # the fixes are the LiDAR positions (of the OXTS track, < 1 mm from truth.csv): the centre is the
        # truth, the radius the declared one (× k ≥ 1)
        assert np.hypot(p.x - truth.easting_m[i], p.y - truth.northing_m[i]) < 1e-3
        assert 4.0 <= p.pos_radius_m < 4.0 * 1.001
        # the course over ground of a drive along a street: within the declared yaw radius of the truth
        assert p.yaw_radius_rad == pytest.approx(np.deg2rad(10.0))
        assert abs(wrap_angle(p.yaw - truth.yaw_rad[i])) < p.yaw_radius_rad


def test_priors_are_matched_by_time_not_by_frame(drive):
    priors = read_priors(drive.sc / "priors.csv", CRS)
    t = np.array([p.timestamp_s for p in priors])
    # frames shifted by 30 ms: still the nearest prior; half a period (50 ms) is the limit
    got = match_priors(priors[::-1], t[1:] + 0.03, 0.05)
    assert [g.frame for g in got.values()] == list(range(len(t) - 1))
    assert [got[k].x for k in got] == [p.x for p in priors[1:]]
    assert match_priors(priors, np.array([t[0] - 0.07, t[-1] + 0.07]), 0.05) == {}


# ------------------------------------------------------------------------------------------ PointCloud2
def _field(name, offset, datatype):
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=1)


def test_pointcloud2_any_offsets_and_datatypes_against_a_per_point_reference():
    rng = np.random.default_rng(4)
    h, w, step, row_step = 3, 5, 23, 5 * 23 + 6  # odd point_step, padded rows
    raw = rng.integers(0, 256, size=h * row_step, dtype=np.uint8)
    # z float64 at 0, x int16 at 9, y float32 at 11, intensity uint8 at 22, big-endian; some NaN z
    buf = bytearray(raw.tobytes())
    ref = []
    for r in range(h):
        for c in range(w):
            o = r * row_step + c * step
            z = float("nan") if (r + c) % 4 == 0 else float(rng.normal())
            x, y, i = int(rng.integers(-300, 300)), float(np.float32(rng.normal())), int(rng.integers(0, 256))
            struct.pack_into(">d", buf, o, z)
            struct.pack_into(">h", buf, o + 9, x)
            struct.pack_into(">f", buf, o + 11, y)
            struct.pack_into(">B", buf, o + 22, i)
            if np.isfinite(z):
                ref.append((x, y, z, i))
    msg = SimpleNamespace(
        fields=[_field("z", 0, 8), _field("x", 9, 3), _field("y", 11, 7), _field("intensity", 22, 2)],
        height=h,
        width=w,
        point_step=step,
        row_step=row_step,
        is_bigendian=True,
        data=np.frombuffer(bytes(buf), dtype=np.uint8),
    )
    pts, inten = pointcloud2_arrays(msg, "test")
    ref = np.array(ref)
    np.testing.assert_array_equal(pts, ref[:, :3])
    np.testing.assert_array_equal(inten, ref[:, 3])
    msg.fields = [_field("a", 0, 7), _field("b", 4, 7), _field("c", 8, 7)]
    with pytest.raises(DatasetError, match="PointCloud2 has fields a, b, c; expected x, y, z"):
        pointcloud2_arrays(msg, "bag: topic /p")


_STRUCT = {1: "b", 2: "B", 3: "h", 4: "H", 5: "i", 6: "I", 7: "f", 8: "d"}
_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
_RANGE = {1: (-(2**7), 2**7), 2: (0, 2**8), 3: (-(2**15), 2**15), 4: (0, 2**16), 5: (-(2**31), 2**31), 6: (0, 2**32)}


def _random_cloud(rng, nan_mode: str):
    """A random PointCloud2 layout (x, y, z, intensity at random non-overlapping offsets, random datatypes,
    byte order, height, padded rows) filled with random values, and its per-point reference (struct)."""
    names = ["x", "y", "z", "intensity"]
    types = {k: int(rng.choice([7, 8])) if rng.random() < 0.7 else int(rng.integers(1, 9)) for k in names}
    offsets, off = {}, int(rng.integers(0, 4))
    for k in rng.permutation(names):
        offsets[str(k)] = off
        off += _SIZE[types[str(k)]] + int(rng.integers(0, 3))
    step = off + int(rng.integers(0, 5))
    h, w = int(rng.integers(1, 5)), int(rng.integers(1, 120))
    row_step = w * step + int(rng.integers(0, 9))
    order = ">" if rng.random() < 0.5 else "<"
    buf = bytearray(rng.integers(0, 256, size=h * row_step, dtype=np.uint8).tobytes())
    n = h * w
    bad = np.zeros(n, dtype=bool)
    if nan_mode == "scattered":
        bad = rng.random(n) < 0.3
    elif nan_mode == "runs":
        for _ in range(int(rng.integers(1, 4))):
            a = int(rng.integers(0, n))
            bad[a : a + int(rng.integers(1, 30))] = True
    ref = []
    for r in range(h):
        for c in range(w):
            p, o = r * w + c, r * row_step + c * step
            vals = {}
            for k in names:
                t = types[k]
                if t in (7, 8):
                    v = float(rng.normal(0, 50))
                    if t == 7:
                        v = float(np.float32(v))
                else:
                    lo, hi = _RANGE[t]
                    v = int(rng.integers(lo, hi))
                vals[k] = v
            if bad[p]:
                floats = [k for k in "xyz" if types[k] in (7, 8)]
                if floats:
                    vals[str(rng.choice(floats))] = float(rng.choice([np.nan, np.inf, -np.inf]))
            for k in names:
                struct.pack_into(order + _STRUCT[types[k]], buf, o + offsets[k], vals[k])
            if all(np.isfinite(vals[k]) for k in "xyz"):
                ref.append([vals[k] for k in names])
    fields = [_field(k, offsets[k], types[k]) for k in names]
    msg = SimpleNamespace(
        fields=fields, height=h, width=w, point_step=step, row_step=row_step, is_bigendian=order == ">",
        data=np.frombuffer(bytes(buf), dtype=np.uint8),
    )  # fmt: skip
    return msg, np.array(ref, dtype=np.float64).reshape(-1, 4)


@pytest.mark.parametrize("nan_mode", ["none", "runs", "scattered"])
def test_pointcloud2_random_layouts_against_a_per_point_reference(nan_mode):
    """Random layouts, both byte orders, organised or not, invalid points none / in a few runs (copied run by
    run) / scattered (boolean index): the points and intensities equal a per-point struct decoding."""
    rng = np.random.default_rng({"none": 11, "runs": 12, "scattered": 13}[nan_mode])
    for _ in range(60):
        msg, ref = _random_cloud(rng, nan_mode)
        pts, inten = pointcloud2_arrays(msg, "test")
        assert pts.dtype == np.float64 and pts.flags.c_contiguous and pts.shape == (len(ref), 3)
        np.testing.assert_array_equal(pts, ref[:, :3])
        np.testing.assert_array_equal(inten, ref[:, 3])


def test_drop_points_few_and_many_runs_equal_a_boolean_index():
    rng = np.random.default_rng(5)
    for n_runs in (1, 2, _FEW_RUNS, _FEW_RUNS + 1, 500):
        n = 4000
        xyz, inten = rng.normal(size=(n, 3)), rng.normal(size=n)
        starts = np.sort(rng.choice(n // 4, size=n_runs, replace=False)) * 4
        bad = np.concatenate([np.arange(a, a + int(rng.integers(1, 4))) for a in starts])
        bad = np.sort(np.concatenate([bad, bad[: len(bad) // 2]]))  # repeats, as one per bad coordinate
        keep = np.ones(n, dtype=bool)
        keep[bad] = False
        want, want_i = xyz[keep], inten[keep]
        out, out_i = _drop_points(xyz.copy(), inten.copy(), bad)  # may compact in place
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(out_i, want_i)
        assert out.flags.c_contiguous and out_i.flags.c_contiguous
        out, out_i = _drop_points(xyz.copy(), None, bad)
        np.testing.assert_array_equal(out, want)
        assert out_i is None


@pytest.mark.parametrize("ros1", [False, True])
def test_pointcloud2_from_a_memoryview_equals_the_bytes_deserialisation(ros1):
    """The reader hands rosbags a memoryview of the message (no copy of its data); the cloud equals the one
    deserialised from ``bytes``, for CDR little- and big-endian and ROS 1."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(6)
    for little in (True, False) if not ros1 else (True,):
        for nan_mode in ("none", "runs", "scattered"):
            cloud, ref = _random_cloud(rng, nan_mode)
            PF = T["sensor_msgs/msg/PointField"]
            hdr = {"seq": 0} if ros1 else {}
            msg = T["sensor_msgs/msg/PointCloud2"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id="velo", **hdr
                ),
                height=cloud.height, width=cloud.width,
                fields=[PF(name=f.name, offset=f.offset, datatype=f.datatype, count=1) for f in cloud.fields],
                is_bigendian=cloud.is_bigendian, point_step=cloud.point_step, row_step=cloud.row_step,
                data=np.array(cloud.data), is_dense=False,
            )  # fmt: skip
            typ = "sensor_msgs/msg/PointCloud2"
            if ros1:
                raw = bytes(ts.serialize_ros1(msg, typ))
                des = ts.deserialize_ros1
            else:
                raw = bytes(ts.serialize_cdr(msg, typ, little_endian=little))
                des = ts.deserialize_cdr
            a, b = des(raw, typ), des(memoryview(raw), typ)
            assert raw_header_stamp_ns(raw, ros1) == 5_000_000_007
            pa, ia = pointcloud2_arrays(a, "test")
            pb, ib = pointcloud2_arrays(b, "test")
            np.testing.assert_array_equal(pb, pa)
            np.testing.assert_array_equal(ib, ia)
            np.testing.assert_array_equal(pb, ref[:, :3])
            np.testing.assert_array_equal(ib, ref[:, 3])


def test_laserscan_bag(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    scan_t = T["sensor_msgs/msg/LaserScan"]
    r = np.array([1.0, 2.0, np.nan, 50.0, 0.01, 3.0], dtype=np.float32)
    with Writer(tmp_path / "scan", version=9) as w:
        c = w.add_connection("/scan", scan_t.__msgtype__, typestore=ts)
        for k in range(3):
            hdr = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=1700000000, nanosec=k * 10**8), frame_id="laser"
            )
            m = scan_t(
                header=hdr,
                angle_min=-0.5,
                angle_max=0.5,
                angle_increment=0.2,
                time_increment=0.0,
                scan_time=0.1,
                range_min=0.1,
                range_max=30.0,
                ranges=r,
                intensities=np.zeros(6, np.float32),
            )
            w.write(c, 1700000000 * 10**9 + k * 10**8, ts.serialize_cdr(m, scan_t.__msgtype__))
    info = detect(tmp_path / "scan")
    assert info.sensor == "rplidar"
    ds = open_dataset(info, build_config({}), "local", np.random.default_rng(0))
    f = ds[1]
    assert f.timestamp_s == pytest.approx(1700000000.1, abs=1e-6) and ds.provides == frozenset({"scan"})
    np.testing.assert_allclose(f.scan.angles, -0.5 + 0.2 * np.arange(6), atol=1e-7)
    assert np.isinf(f.scan.ranges[[2, 3, 4]]).all()  # NaN, beyond range_max, below range_min
    a = f.scan.angles[[0, 1, 5]]
    np.testing.assert_allclose(
        f.scan.points[:, :2], np.column_stack([[1, 2, 3] * np.cos(a), [1, 2, 3] * np.sin(a)]), atol=1e-6
    )
    assert info.extra["sensor_bounds"]["kind"] == "2d"


# ------------------------------------------------------------------------------------------ runs
def _hybrid_and_mcl(path, out, drive, cfg):
    run(path, cfg, out, methods=["hybrid", "mcl"])
    return {m: pd.read_csv(out / m / "estimates.csv") for m in ("hybrid", "mcl")}


@pytest.fixture(scope="module")
def kitti_run(drive):
    cfg = build_config({"map": {"path": str(drive.sc / "map.osm")}, "prior": {"path": str(drive.sc / "priors.csv")}})
    return _hybrid_and_mcl(drive.raw, drive.tmp / "kitti", drive, cfg)


def _rmse(est, truth):
    return float(np.sqrt(np.mean((est.easting_m - truth.easting_m) ** 2 + (est.northing_m - truth.northing_m) ** 2)))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_run_gives_the_kitti_copy_estimates_and_sets(drive, kitti_run, storage, capsys):
    out = drive.tmp / f"bag_{storage}"
    code, _, err = _cli(
        capsys,
        "-q",
        "run",
        drive.bags[storage],
        "--map",
        drive.sc / "map.osm",
        "--priors",
        drive.sc / "priors.csv",
        "--sensor",
        "hdl64",
        "--methods",
        "hybrid,mcl",
        "--out",
        out,
    )
    assert code == 0, err
    meta = json.loads((out / "run.json").read_text())
    assert meta["dataset_kind"] == "rosbag" and meta["clock"] == "posix" and meta["truth"] == "none"
    a, b = kitti_run["hybrid"], pd.read_csv(out / "hybrid" / "estimates.csv")
    assert (b.status == "ok").all() and len(b) == FRAMES
    np.testing.assert_allclose(b.timestamp_s, a.timestamp_s, rtol=0, atol=1e-6)
    for c in ("easting_m", "northing_m", "yaw_rad", "theta_lo_rad", "theta_hi_rad"):
        np.testing.assert_allclose(b[c], a[c], rtol=0, atol=1e-6)
    for wa, wb in zip(a.polygon_wkt, b.polygon_wkt, strict=True):
        assert shapely.hausdorff_distance(shapely.from_wkt(wa), shapely.from_wkt(wb)) <= 1e-6
    truth = pd.read_csv(drive.sc / "truth.csv")
    rk = _rmse(kitti_run["mcl"], truth)
    rb = _rmse(pd.read_csv(out / "mcl" / "estimates.csv"), truth)
    assert abs(rb - rk) <= 0.10 * rk, (rb, rk)


def test_kitti_timestamps_are_posix_utc(drive, kitti_run):
    lines = (drive.raw / "oxts" / "timestamps.txt").read_text().split("\n")
    want = [dt.datetime.strptime(s[:26], "%Y-%m-%d %H:%M:%S.%f").replace(tzinfo=dt.UTC).timestamp() for s in lines if s]
    np.testing.assert_allclose(kitti_run["hybrid"].timestamp_s, want, rtol=0, atol=1e-6)
    assert json.loads((drive.tmp / "kitti" / "run.json").read_text())["clock"] == "posix"
    # the simulated drive's priors.csv and truth.csv are on the same clock
    np.testing.assert_allclose(pd.read_csv(drive.sc / "priors.csv").timestamp_s, want, rtol=0, atol=1e-5)
    np.testing.assert_allclose(pd.read_csv(drive.sc / "truth.csv").timestamp_s, want, rtol=0, atol=1e-5)


def test_laser_log_without_a_clock_says_synthetic(tmp_path):
    lines = []
    for k in range(12):  # every timestamp 0: an unusable clock
        x = 0.2 * k
        lines.append(f"FLASER 5 {' '.join(['3.0'] * 5)} {x} 0.0 0.0 {x} 0.0 0.0 0.0 host 0.0")
    log_path = tmp_path / "z.log"
    log_path.write_text("\n".join(lines) + "\n")
    run(log_path, build_config({}), tmp_path / "r", methods=["prior"])
    assert json.loads((tmp_path / "r" / "run.json").read_text())["clock"] == "synthetic"


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("layout", ["directory", "file"])
def test_cut_off_mcap_keeps_the_frames_before(drive, tmp_path, caplog, layout):
    """A recording killed part way: the MCAP file has no summary and no footer and ends inside a record."""
    if layout == "directory":
        bag = shutil.copytree(drive.bags["mcap"], tmp_path / "cut")
        (f,) = bag.glob("*.mcap")
    else:
        bag = f = tmp_path / "cut.mcap"
        shutil.copy(next(drive.bags["mcap"].glob("*.mcap")), f)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.6)])
    with caplog.at_level("WARNING"):
        ds = open_dataset(detect(bag), _cfg(drive), CRS, np.random.default_rng(0))
    assert 1 <= len(ds) < FRAMES
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert str(bag) in msg and "cut off" in msg and "frames before are kept" in msg
    kitti = open_dataset(detect(drive.raw), _cfg(drive), CRS, np.random.default_rng(0))
    for i in range(len(ds)):
        np.testing.assert_array_equal(ds[i].scan.points, kitti[i].scan.points)


def test_truncated_sqlite_and_ros1_are_one_line_errors(drive, tmp_path, capsys):
    cut = shutil.copytree(drive.bags["sqlite3"], tmp_path / "cut")
    (db,) = cut.glob("*.db3")
    for p, src in ((db, db), (tmp_path / "cut.bag", drive.bags["ros1"])):
        data = src.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    for bag in (cut, tmp_path / "cut.bag"):
        code, _, err = _cli(
            capsys, "run", bag, "--map", drive.sc / "map.osm", "--sensor", "hdl64", "--out", tmp_path / "o"
        )
        err = _one_line_error(code, err)
        assert str(bag) in err and "cannot open the ROS bag" in err and "reindex" in err


def test_bag_errors_name_the_bag_the_topic_and_what_was_expected(drive, tmp_path, capsys):
    args = ("--map", drive.sc / "map.osm", "--priors", drive.sc / "priors.csv", "--out", tmp_path / "o")
    # no LiDAR topic
    b = write_bag(drive.raw, tmp_path / "nolidar", CRS, lidar_topic="/ignored", fields="xyz")
    no_lidar = tmp_path / "odom_only"
    _copy_without_topic(b, no_lidar, "/ignored")
    err = _one_line_error(*_cli(capsys, "run", no_lidar, "--sensor", "hdl64", *args)[::2])
    assert (
        str(no_lidar) in err and "no LiDAR topic" in err and "sensor_msgs/PointCloud2 or sensor_msgs/LaserScan" in err
    )
    assert "/odom (nav_msgs/Odometry)" in err
    # two candidate topics
    two = write_bag(drive.raw, tmp_path / "two", CRS, extra_lidar_topic="/points_raw")
    err = _one_line_error(*_cli(capsys, "run", two, "--sensor", "hdl64", *args)[::2])
    assert str(two) in err and "/points_raw, /velodyne_points" in err and "--topics lidar=" in err
    code, _, err = _cli(
        capsys, "-q", "run", two, "--sensor", "hdl64", "--topics", "lidar=/points_raw", "--methods", "prior", *args
    )
    assert code == 0, err
    err = _one_line_error(*_cli(capsys, "run", two, "--sensor", "hdl64", "--topics", "lidar=/odom", *args)[::2])
    assert "topic /odom is nav_msgs/Odometry, expected sensor_msgs/PointCloud2 or sensor_msgs/LaserScan" in err
    code, _, err = _cli(capsys, "run", two, "--topics", "camera=/x", *args)
    assert code == 2 and "--topics" in err
    # a PointCloud2 without x / y / z
    abc = write_bag(drive.raw, tmp_path / "abc", CRS, fields="abc")
    err = _one_line_error(*_cli(capsys, "run", abc, "--sensor", "hdl64", *args)[::2])
    assert str(abc) in err and "topic /velodyne_points" in err and "expected x, y, z" in err
    # no --sensor for a PointCloud2
    err = _one_line_error(*_cli(capsys, "run", drive.bags["mcap"], *args)[::2])
    assert str(drive.bags["mcap"]) in err and "--sensor" in err


def _copy_without_topic(src: Path, dst: Path, drop: str) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer

    with AnyReader([src]) as r, Writer(dst, version=9) as w:
        conns = {}
        for c in r.connections:
            if c.topic != drop:
                conns[c.id] = w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
        for c, t, raw in r.messages([c for c in r.connections if c.topic != drop]):
            w.write(conns[c.id], t, raw)


def test_parse_topics():
    assert parse_topics("lidar=/a, odom=/b,gnss=/c") == {"lidar": "/a", "odom": "/b", "gnss": "/c"}
    with pytest.raises(ConfigError, match="ROLE one of lidar, odom, gnss"):
        parse_topics("lidar:/a")


def test_mount_is_read_from_tf_static(drive):
    """The odometry is of base_link; without /tf_static the increments would be base_link's, not the
    LiDAR's: check that the mount in the bag is what turns them into the KITTI (LiDAR) increments."""
    from hybridloc_cli.geometry.se2 import compose as se2_compose
    from hybridloc_cli.geometry.se2 import inverse as se2_inverse

    bag = open_dataset(detect(drive.bags["mcap"]), _cfg(drive), CRS, np.random.default_rng(0))
    kitti = open_dataset(detect(drive.raw), _cfg(drive), CRS, np.random.default_rng(0))
    m = np.array([MOUNT[0], MOUNT[1], MOUNT[3]])
    d_lidar = kitti[3].odometry.delta
    d_base = se2_compose(se2_compose(m, d_lidar), se2_inverse(m))
    assert np.linalg.norm(d_base[:2] - d_lidar[:2]) > 5e-3  # the two differ measurably ...
    np.testing.assert_allclose(bag[3].odometry.delta[:2], d_lidar[:2], atol=1e-3)  # ... and the bag gives the LiDAR's


def test_kitti_strings_are_utc_whatever_the_machines_time_zone(monkeypatch):
    import calendar
    import time

    from hybridloc_cli.datasets.kitti import posix_seconds

    stamp = dt.datetime(2011, 9, 26, 13, 2, 25, 964389)  # naive, as pykitti parses timestamps.txt
    want = calendar.timegm(stamp.timetuple()) + 0.964389
    monkeypatch.setenv("TZ", "America/New_York")
    time.tzset()
    try:
        assert posix_seconds([stamp])[0] == pytest.approx(want, abs=1e-6)
        assert stamp.timestamp() != pytest.approx(want, abs=1.0)  # what a naive .timestamp() would give
    finally:
        monkeypatch.undo()
        time.tzset()
