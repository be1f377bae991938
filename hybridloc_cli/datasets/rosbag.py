"""ROS bags as datasets (DESIGN §2), read with the ``rosbags`` library — no ROS installation.

A bag is a rosbag2 directory (``metadata.yaml`` + sqlite3 ``.db3`` or ``.mcap`` storage), a bare ``.db3`` /
``.mcap`` storage file (an interrupted recording without ``metadata.yaml``), or a ROS 1 ``.bag`` file; all
are opened through :class:`rosbags.highlevel.AnyReader`.

Topics are found by message type; ``dataset.topics`` (``--topics lidar=/x,odom=/y,gnss=/z``) picks them
where several fit:

- ``lidar``: ``sensor_msgs/PointCloud2`` or ``sensor_msgs/LaserScan``. **The frames are the LiDAR messages
  in the order recorded**; a frame's time is its ``header.stamp`` (POSIX seconds, the bag's clock; the
  record time where a driver leaves the stamp at zero). PointCloud2 fields are found by name — ``x``, ``y``,
  ``z`` and optionally ``intensity`` — at any offsets and of any numeric datatype, organised (height > 1) or
  not, either byte order, rows padded (``row_step`` > ``width · point_step``) or not; points with a
  non-finite coordinate are dropped. The decoding is one strided numpy view of the buffer per field
  (:func:`pointcloud2_arrays`), no loop over points. LaserScan beams become points in the scan plane
  (z = 0); beams outside [range_min, range_max] are no-returns (``inf`` in ``Scan.ranges``).
- ``odom``: ``nav_msgs/Odometry``. The pose of ``child_frame_id`` in the odometry frame is interpolated at
  each LiDAR stamp (linear in x, y and unwrapped yaw) and carried to the LiDAR through the static transform
  child → LiDAR frame of ``/tf_static`` when the two frames differ; a frame's odometry is the increment
  from the previous frame (DESIGN §2 ``Odometry.delta``, in the previous LiDAR frame), its velocities the
  trapezoid mean of the twists at both stamps.
- ``gnss``: ``sensor_msgs/NavSatFix``. Used for priors when no priors CSV is given: the fix interpolated at
  the LiDAR stamp, the *declared* radii (``prior.pos_radius_m``, ``prior.yaw_radius_deg``) and the course
  over ground of the fixes as the yaw centre (the LiDAR is taken to look along the direction of travel; the
  declared yaw radius must cover its mounting yaw and any side slip). Where the fixes move less than
  :data:`COURSE_BASELINE_M` within :data:`COURSE_WINDOW_S` the course is unknown and the yaw radius is π.
  Fixes with ``status < 0`` (no fix) are ignored.

Priors from a CSV (``--priors``) are matched to the frames by ``timestamp_s`` (nearest prior within half
the median frame period), not by the ``frame`` column. Bags carry no ground truth: compare with your own
reference trajectory (``evo_ape tum``, docs/datasets.md).

A bag that stops being readable part way (a truncated or damaged recording) keeps the frames before the
damage, with one WARNING naming the bag, the topic and the reason; a bag unreadable from the start, one
without a LiDAR topic, several candidate topics without ``--topics``, or a PointCloud2 without x / y / z
raise :class:`DatasetError` naming the bag, the topic and what was expected.
"""

from __future__ import annotations

import atexit
import logging
import operator
import sqlite3
from collections import defaultdict, deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DatasetError, PriorError
from ..geometry.se2 import compose as se2_compose
from ..geometry.se2 import inverse as se2_inverse
from ..maps.projection import to_map, utm_crs_for
from ..types import Frame, Odometry, Prior, Scan, wrap_angle
from .base import Dataset, DatasetInfo
from .kitti import se2_from_matrix
from .priors import read_priors

log = logging.getLogger(__name__)

LIDAR_TYPES = ("sensor_msgs/PointCloud2", "sensor_msgs/LaserScan")
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "lidar": LIDAR_TYPES,
    "odom": ("nav_msgs/Odometry",),
    "gnss": ("sensor_msgs/NavSatFix",),
}
"""The roles ``--topics`` names and the message types that fit each."""
TF_STATIC_TYPE = "tf2_msgs/TFMessage"

#: the course over ground needs the fixes to move at least this much (m) ...
COURSE_BASELINE_M = 2.0
#: ... within this time either side of the frame (s)
COURSE_WINDOW_S = 2.0

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_ROS1_MAGIC = b"#ROSBAG V2.0\n"

# sensor_msgs/PointField datatypes → numpy kinds and sizes
_POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _norm_type(msgtype: str) -> str:
    """'sensor_msgs/msg/PointCloud2' and ROS 1's 'sensor_msgs/PointCloud2' → 'sensor_msgs/PointCloud2'."""
    return msgtype.replace("/msg/", "/")


def _read_errors() -> tuple[type[BaseException], ...]:
    """What rosbags and its storage back-ends raise on damaged data."""
    import apsw
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        apsw.Error,
        sqlite3.Error,
        OSError,
        EOFError,
        ValueError,
        IndexError,
        KeyError,
        AssertionError,
    )


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ----------------------------------------------------------------------------------------------------
# detection


def _magic(path: Path, n: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError:
        return b""


def bag_source(path: Path) -> Path | None:
    """The path to hand to ``AnyReader`` when ``path`` is a bag, else None.

    A rosbag2 directory (``metadata.yaml`` naming ``rosbag2_bagfile_information``), a directory without
    ``metadata.yaml`` holding exactly one ``.db3`` / ``.mcap`` file (that file), a ``.db3`` / ``.mcap`` file,
    or a ROS 1 ``.bag``. A ``.bag`` / ``.mcap`` file with the wrong magic bytes raises :class:`DatasetError`.
    """
    path = Path(path)
    if path.is_dir():
        meta = path / "metadata.yaml"
        if meta.is_file():
            try:
                head = meta.read_text(errors="replace")[:4096]
            except OSError:
                return None
            return path if "rosbag2_bagfile_information" in head else None
        storage = sorted([*path.glob("*.db3"), *path.glob("*.mcap")])
        if len(storage) == 1:
            return storage[0]
        if len(storage) > 1:
            raise DatasetError(
                f"{path}: {len(storage)} rosbag2 storage files ({', '.join(p.name for p in storage)}) but no "
                "metadata.yaml to order them; rebuild it (`ros2 bag reindex`) or pass one file"
            )
        return None
    if not path.is_file():
        return None
    suffix = path.suffix.lower()
    if suffix == ".bag":
        if _magic(path, len(_ROS1_MAGIC)) != _ROS1_MAGIC:
            raise DatasetError(f"{path}: not a ROS 1 bag (expected the header '#ROSBAG V2.0')")
        return path
    if suffix == ".mcap":
        if _magic(path, len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            raise DatasetError(f"{path}: not an MCAP file (expected the MCAP magic bytes)")
        return path
    if suffix == ".db3" and _magic(path, len(_SQLITE_MAGIC)) == _SQLITE_MAGIC:
        return path
    return None


def _open_reader(source: Path, bag: Path, *, index_only: bool = False):
    """An opened ``AnyReader`` (standard ROS 2 types as fallback for bags without definitions); a bag that
    cannot be opened raises :class:`DatasetError` naming it and the reason.

    ``index_only``: the storage's own reader (``rosbags.rosbag2.Reader`` / ``rosbags.rosbag1.Reader``, the ones
    ``AnyReader`` wraps), for its ``connections``: it does not parse the bag's message definitions into a
    typestore, a third of the cost of opening."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        if index_only:
            from rosbags.rosbag1 import Reader as Reader1
            from rosbags.rosbag2 import Reader as Reader2

            reader = (Reader1 if source.suffix == ".bag" else Reader2)(source)  # AnyReader's choice
        else:
            reader = AnyReader([source], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
        _map_sqlite_storages(reader)
    except _read_errors() as exc:
        raise DatasetError(
            f"{bag}: cannot open the ROS bag ({_reason(exc)}); expected a readable rosbag2 (sqlite3 / mcap) or "
            "ROS 1 bag — a recording cut off before its index or footer needs `ros2 bag reindex` / "
            "`mcap recover` / `rosbag reindex`"
        ) from None
    return reader


#: bytes of a rosbag2 sqlite3 file SQLite maps into memory (``PRAGMA mmap_size``; SQLite caps it at its
#: compile-time ``SQLITE_MAX_MMAP_SIZE`` — 2^48 in apsw 3.55's bundled SQLite — and at the file's size)
SQLITE_MMAP_BYTES = 1 << 40


def _sqlite_storages(reader) -> list:
    """rosbags' ``Sqlite3Reader`` objects behind an opened ``AnyReader`` or ``rosbags.rosbag2.Reader``."""
    out = []
    for r in getattr(reader, "readers", [reader]):
        storage = getattr(r, "storage", None)
        for s in getattr(storage, "storages", [storage]):
            if type(s).__name__ == "Sqlite3Reader" and getattr(s, "dbconn", None) is not None:
                out.append(s)
    return out


def _map_sqlite_storages(reader) -> None:
    """Let SQLite read rosbag2 sqlite3 files through a memory map (``PRAGMA mmap_size``) instead of one
    ``pread`` per 4 KiB page: a 2.8 MB PointCloud2 blob spans ~690 overflow pages, whose system calls were
    two thirds of the 0.7 ms rosbags took to read it (0.25–0.3 ms mapped, same query, same rows). rosbags
    opens the database read-only and ``immutable=1``; SQLite maps at most the file's size at open and reads
    past it as before, so a truncated file still fails with SQLite's error, not a signal."""
    import apsw

    for s in _sqlite_storages(reader):
        try:
            s.dbconn.execute(f"PRAGMA mmap_size={SQLITE_MMAP_BYTES}")
        except apsw.Error:  # a build without mmap: SQLite reads as before
            pass


def _topics(reader) -> dict[str, str]:
    """topic → normalised message type (the first connection's)."""
    out: dict[str, str] = {}
    for c in reader.connections:
        out.setdefault(c.topic, _norm_type(c.msgtype))
    return out


def recover_mcap(path: Path) -> tuple[Path, int] | None:
    """A readable copy of an MCAP file cut off part way (a recording that was killed: no summary, no footer),
    or None when ``path`` does not look like one.

    The top-level records (opcode byte, uint64 length, body) are walked from the header to the last one that
    is complete; that prefix plus a ``DataEnd`` record and an empty footer (no summary) is written to a
    temporary file, which rosbags reads by scanning. Returns (the copy, the bytes dropped).
    """
    import tempfile

    data = Path(path).read_bytes()
    if not data.startswith(_MCAP_MAGIC):
        return None
    pos, end = len(_MCAP_MAGIC), len(data)
    while pos + 9 <= end:
        op = data[pos]
        (size,) = np.frombuffer(data, dtype="<u8", count=1, offset=pos + 1)
        if op in (0x0F, 0x02) or pos + 9 + int(size) > end:  # DataEnd / Footer, or the cut record
            break
        pos += 9 + int(size)
    if pos == end:
        return None
    data_end = b"\x0f" + (4).to_bytes(8, "little") + (0).to_bytes(4, "little")
    footer = b"\x02" + (20).to_bytes(8, "little") + bytes(20)
    fd, name = tempfile.mkstemp(prefix="hybridloc-recovered-", suffix=".mcap")
    with open(fd, "wb") as fh:
        fh.write(data[:pos] + data_end + footer + _MCAP_MAGIC)
    atexit.register(Path(name).unlink, missing_ok=True)  # the copy lives as long as the process
    return Path(name), end - pos


def _mcap_storage(source: Path) -> Path | None:
    if source.suffix == ".mcap":
        return source
    if source.is_dir():
        files = sorted(source.glob("*.mcap"))
        return files[0] if len(files) == 1 else None
    return None


def detect(path: Path) -> DatasetInfo | None:
    """A ROS bag (see :func:`bag_source`), or None. Opens the bag's index to list its topics; an MCAP file
    cut off part way is read through :func:`recover_mcap` (one WARNING)."""
    source = bag_source(Path(path))
    if source is None:
        return None
    try:
        reader = _open_reader(source, Path(path), index_only=True)
    except DatasetError:
        storage = _mcap_storage(source)
        recovered = recover_mcap(storage) if storage is not None else None
        if recovered is None:
            raise
        source, dropped = recovered
        reader = _open_reader(source, Path(path), index_only=True)
        log.warning(
            "%s: the MCAP file ends part way through a record (a recording cut off: no summary, no footer); "
            "reading the %d bytes before the cut (%d dropped), the frames before are kept",
            path,
            source.stat().st_size,
            dropped,
        )
    try:
        topics = _topics(reader)
    finally:
        reader.close()
    lidar_types = {t for t in topics.values() if t in LIDAR_TYPES}
    sensor = "rplidar" if lidar_types == {"sensor_msgs/LaserScan"} else "hdl64"
    return DatasetInfo(
        kind="rosbag",
        path=Path(path),
        sensor=sensor,
        extra={"source": source, "topics": topics, "format": "ros1" if source.suffix == ".bag" else "rosbag2"},
    )


# ----------------------------------------------------------------------------------------------------
# topics


def parse_topics(text: str) -> dict[str, str]:
    """``"lidar=/x,odom=/y"`` → {"lidar": "/x", "odom": "/y"}; ConfigError naming a bad entry."""
    out: dict[str, str] = {}
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        key, eq, topic = item.partition("=")
        key, topic = key.strip(), topic.strip()
        if not eq or key not in ROLE_TYPES or not topic:
            raise ConfigError(
                f"--topics {text}: expected ROLE=TOPIC entries with ROLE one of {', '.join(ROLE_TYPES)}, got {item!r}"
            )
        out[key] = topic
    return out


def choose_topics(bag: Path, topics: dict[str, str], wanted: dict[str, str] | None) -> dict[str, str | None]:
    """The topic of each role (``lidar`` required, ``odom`` / ``gnss`` optional).

    Raises
    ------
    DatasetError
        No LiDAR topic; several topics fit a role and ``wanted`` names none; a named topic is missing or of
        a type that does not fit its role.
    """
    wanted = dict(wanted or {})
    for role in wanted:
        if role not in ROLE_TYPES:
            raise ConfigError(f"dataset.topics: unknown role {role!r}; expected {', '.join(ROLE_TYPES)}")
    listing = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
    chosen: dict[str, str | None] = {}
    for role, types in ROLE_TYPES.items():
        fit = sorted(t for t, m in topics.items() if m in types)
        want = " or ".join(types)
        if role in wanted:
            t = wanted[role]
            if t not in topics:
                raise DatasetError(f"{bag}: --topics {role}={t}: no such topic (topics: {listing})")
            if topics[t] not in types:
                raise DatasetError(f"{bag}: --topics {role}={t}: topic {t} is {topics[t]}, expected {want}")
            chosen[role] = t
        elif len(fit) > 1:
            raise DatasetError(
                f"{bag}: several topics fit {role} ({', '.join(fit)}, expected one {want}); choose one with "
                f"--topics {role}={fit[0]}"
            )
        elif fit:
            chosen[role] = fit[0]
        elif role == "lidar":
            raise DatasetError(f"{bag}: no LiDAR topic; expected a {want} topic (topics: {listing})")
        else:
            chosen[role] = None
    return chosen


# ----------------------------------------------------------------------------------------------------
# messages → arrays


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def raw_header_stamp_ns(raw: bytes | memoryview, ros1: bool) -> int:
    """``header.stamp`` (ns) of a serialised message that starts with a ``std_msgs/Header``, without
    deserialising the rest: ROS 1 ``seq, sec, nsec`` (uint32, little-endian); CDR a 4-byte encapsulation
    (byte 1 = 1: little-endian) then ``sec`` int32, ``nanosec`` uint32."""
    b = bytes(raw[:12])
    if len(b) < 12:
        raise ValueError(f"message of {len(b)} bytes is too short for a std_msgs/Header")
    order = "<" if ros1 or b[1] == 1 else ">"
    sec = int(np.frombuffer(b, dtype=f"{order}i4", count=1, offset=4)[0])
    nsec = int(np.frombuffer(b, dtype=f"{order}u4", count=1, offset=8)[0])
    return sec * 1_000_000_000 + nsec


def pointcloud2_arrays(msg, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """x, y, z (and intensity) of a ``sensor_msgs/PointCloud2``, vectorised.

    Each field is a strided numpy view of the buffer with the field's offset, datatype and byte order
    (rows of ``row_step`` bytes, ``width`` points of ``point_step`` bytes each, ``height`` rows), cast to
    float64 in one copy into its column of the result; the points are compacted (those with a non-finite
    coordinate dropped) only when one is not finite.

    Returns
    -------
    points, intensity
        (N, 3) float64 (m, the cloud's frame) and (N,) float64 or None when there is no intensity field.

    Raises
    ------
    DatasetError
        ``where``: … naming what is missing or inconsistent (no x / y / z field, a field past the point,
        a buffer shorter than ``row_step · height``).
    """
    fields = {f.name: f for f in msg.fields}
    names = [f.name for f in msg.fields]
    missing = [k for k in ("x", "y", "z") if k not in fields]
    if missing:
        raise DatasetError(
            f"{where}: PointCloud2 has fields {', '.join(names) or 'none'}; expected x, y, z (and optionally intensity)"
        )
    order = ">" if msg.is_bigendian else "<"
    step = int(msg.point_step)
    use = [k for k in ("x", "y", "z", "intensity") if k in fields]
    formats, offsets = [], []
    for k in use:
        f = fields[k]
        kind = _POINTFIELD_DTYPES.get(int(f.datatype))
        if kind is None:
            raise DatasetError(f"{where}: PointCloud2 field {k!r} has datatype {f.datatype}, expected 1–8")
        dt = np.dtype(order + kind)
        if int(f.offset) + dt.itemsize > step:
            raise DatasetError(f"{where}: PointCloud2 field {k!r} at offset {f.offset} does not fit point_step {step}")
        formats.append(dt)
        offsets.append(int(f.offset))
    height, width, row_step = int(msg.height), int(msg.width), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    if width * step > row_step or data.size < height * row_step:
        raise DatasetError(
            f"{where}: PointCloud2 of {height}×{width} points, point_step {step}, row_step {row_step} needs "
            f"{height * row_step} bytes, has {data.size}"
        )

    def view(dt, off):
        """A field as a strided (height, width) view of the buffer: rows of row_step bytes, points of
        point_step bytes."""
        return np.ndarray((height, width), dtype=dt, buffer=data, offset=off, strides=(row_step, step))

    # one field at a time into the (N, 3) float64 result, cast (and byte-swapped) in the copy: each copy's
    # inner loop runs along a row of points; numpy's cast of an (N, 3) view of the buffer runs an inner loop
    # of 3 and is ~2.5× slower
    n = height * width
    xyz = np.empty((n, 3), dtype=np.float64)
    for j in range(3):
        xyz[:, j].reshape(height, width)[...] = view(formats[j], offsets[j])
    intensity = None
    if len(use) == 4:
        intensity = np.empty(n, dtype=np.float64)
        intensity.reshape(height, width)[...] = view(formats[3], offsets[3])
    finite = np.isfinite(xyz)
    if not finite.all():
        xyz, intensity = _drop_points(xyz, intensity, np.flatnonzero(~finite) // 3)
    return xyz, intensity


#: clouds with at most this many runs of invalid points are compacted in place, run by run (else by one
#: boolean index)
_FEW_RUNS = 64


def _drop_points(
    xyz: np.ndarray, intensity: np.ndarray | None, bad: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """``xyz`` (N, 3) and ``intensity`` (N,) — C-contiguous float64 arrays of the caller's own, which this
    may overwrite — without the points ``bad`` (indices, ascending, repeats allowed).

    Invalid points in a few runs (an organised cloud padded at the end of its rows, a row of no-returns): the
    runs of valid points between them are moved down in place (``memmove``, which allows the overlap) and
    the first N − dropped rows returned, no second array of the cloud's size allocated; in many runs
    (no-returns scattered over the cloud): a boolean index of the rows as single 24-byte items (a void view),
    far faster than a 2D boolean index."""
    import ctypes

    n = len(xyz)
    if not len(bad):
        return xyz, intensity
    bad = bad[np.concatenate(([True], bad[1:] != bad[:-1]))]
    first = np.concatenate(([0], np.flatnonzero(np.diff(bad) != 1) + 1))  # where each run of bad starts
    if len(first) <= _FEW_RUNS:
        arrays = [(xyz, 24)] if intensity is None else [(xyz, 24), (intensity, 8)]
        for arr, _size in arrays:
            if not (arr.dtype == np.float64 and arr.flags.c_contiguous and arr.flags.writeable):
                raise ValueError("_drop_points needs writeable C-contiguous float64 arrays")
        run_start = bad[first]
        run_stop = bad[np.concatenate((first[1:] - 1, [len(bad) - 1]))] + 1
        keep_start = np.concatenate(([0], run_stop)).tolist()
        keep_stop = np.concatenate((run_start, [n])).tolist()
        o = 0
        for a, b in zip(keep_start, keep_stop, strict=True):
            if b > a and a != o:
                for arr, size in arrays:
                    base = arr.ctypes.data
                    ctypes.memmove(base + o * size, base + a * size, (b - a) * size)
            o += max(b - a, 0)
        return xyz[:o], None if intensity is None else intensity[:o]
    keep = np.ones(n, dtype=bool)
    keep[bad] = False
    row = np.dtype((np.void, 24))
    out = xyz.view(row).ravel()[keep].view(np.float64).reshape(-1, 3)
    return out, None if intensity is None else intensity[keep]


def laserscan_arrays(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (K, 3) of the returns, ranges (M,) with ``inf`` for no-returns, angles (M,)) of a
    ``sensor_msgs/LaserScan`` (rad, counter-clockwise from the scanner's x axis)."""
    r = np.asarray(msg.ranges, dtype=np.float64).copy()
    a = float(msg.angle_min) + float(msg.angle_increment) * np.arange(len(r))
    ok = np.isfinite(r) & (r >= float(msg.range_min)) & (r <= float(msg.range_max))
    r[~ok] = np.inf
    pts = np.zeros((int(ok.sum()), 3))
    pts[:, 0] = r[ok] * np.cos(a[ok])
    pts[:, 1] = r[ok] * np.sin(a[ok])
    return pts, r, a


def _quat_yaw(q) -> float:
    """Heading of the x axis projected on the x-y plane (rad) of a geometry_msgs/Quaternion."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _transform_matrix(t) -> np.ndarray:
    """(4, 4) of a geometry_msgs/Transform (child in parent)."""
    from scipy.spatial.transform import Rotation

    q = t.rotation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return T


def static_transform(edges: dict[tuple[str, str], np.ndarray], parent: str, child: str) -> np.ndarray | None:
    """(4, 4) pose of frame ``child`` in frame ``parent`` through the static tree (either direction of each
    edge), or None when they are not connected."""
    if parent == child:
        return np.eye(4)
    graph: dict[str, list[tuple[str, np.ndarray]]] = defaultdict(list)
    for (p, c), T in edges.items():
        graph[p].append((c, T))
        graph[c].append((p, np.linalg.inv(T)))
    seen = {parent: np.eye(4)}
    todo = deque([parent])
    while todo:
        f = todo.popleft()
        for g, T in graph[f]:
            if g not in seen:
                seen[g] = seen[f] @ T
                if g == child:
                    return seen[g]
                todo.append(g)
    return None


# ----------------------------------------------------------------------------------------------------
# MCAP: frames read straight from the file


_MCAP_MESSAGE = 0x05
_MCAP_MESSAGE_INDEX = 0x07
#: opcode (1) + record length (8) + channel id (2), sequence (4), log time (8), publish time (8)
_MCAP_MESSAGE_HEAD = 31


def _single_storage(reader, topic: str, kind: str):
    """(rosbags' storage reader of class ``kind``, the topic's connections) when the bag is one uncompressed
    storage file with one connection for ``topic`` — the only case the own frame reads handle — else None."""
    readers = getattr(reader, "readers", [])
    conns = [c for c in reader.connections if c.topic == topic]
    if len(readers) != 1 or len(conns) != 1:
        return None
    storage = getattr(readers[0], "storage", None)
    if type(storage).__name__ == "DirectoryReader":
        if getattr(storage.metadata, "compression_mode", None) or len(storage.storages) != 1:
            return None
        storage = storage.storages[0]
    if type(storage).__name__ != kind:
        return None
    return storage, conns


class _McapFrames:
    """The LiDAR messages of a rosbag2 MCAP file read with one ``readinto`` each from their place in the file,
    found through the chunk index rosbags parsed at open and the chunks' message index records.

    rosbags reads a message by reading its whole chunk into ``bytes``, copying the message record out of it
    and the payload out of that (three copies of a 2.8 MB cloud, 0.35–0.45 ms); here the payload is read
    once, into a buffer the dataset keeps (0.13 ms). Only for what rosbags yields unchanged from the chunk:
    a single storage file without per-message compression, uncompressed chunks, one channel for the topic
    and message index records for every chunk holding it (:meth:`build` returns None otherwise, and the
    frames are read through rosbags). The messages are those rosbags yields, in its order (log time, then
    chunk, then place in the chunk): :meth:`build` requires their log times to be exactly the index pass's;
    each read checks the record's opcode, channel, log time and extent, and returns None on any mismatch or
    short read (the caller then reads through rosbags, whose errors a damaged file gets)."""

    def __init__(self, path: Path, conn, channel: int, records: list[tuple[int, int]], log_ns: np.ndarray) -> None:
        self.path = path
        self.conn = conn  # the reader's connection of the topic (what rosbags yields with the message)
        self.channel = channel
        self.records = records  # per frame: (file offset of the message record, end of its chunk's records)
        self.log_ns = log_ns
        self._fh = open(path, "rb", buffering=0)  # kept open for the reads; closed by close()
        self._buf = bytearray()

    @classmethod
    def build(cls, reader, topic: str, log_ns: np.ndarray) -> _McapFrames | None:
        import struct

        found = _single_storage(reader, topic, "McapReader")
        if found is None or not getattr(found[0], "chunks", None):
            return None
        storage, conns = found
        channels = [c.id for c in storage.connections if c.topic == topic]
        if len(channels) != 1:
            return None
        (channel,) = channels
        entries: list[tuple[int, int, int, int]] = []  # log time, chunk offset, record offset, chunk end
        with open(storage.path, "rb") as fh:
            for chunk in storage.chunks:
                if not chunk.channel_count.get(channel, 0):
                    continue
                where = chunk.message_index_offsets.get(channel)
                if chunk.compression != "" or where is None:
                    return None
                fh.seek(where)
                head = fh.read(9)
                if len(head) != 9 or head[0] != _MCAP_MESSAGE_INDEX:
                    return None
                (size,) = struct.unpack_from("<Q", head, 1)
                body = fh.read(size)
                if len(body) != size or size < 6:
                    return None
                cid, n = struct.unpack_from("<HI", body)
                if cid != channel or n % 16 or 6 + n > size:
                    return None
                # the chunk's records: after opcode, length, start / end time, uncompressed size, crc,
                # compression string and compressed size (rosbags' msgsrc reads them from there)
                base = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression)
                end = base + chunk.uncompressed_size
                for t, off in struct.iter_unpack("<QQ", body[6 : 6 + n]):
                    entries.append((t, chunk.chunk_start_offset, base + off, end))
        entries.sort()
        times = np.fromiter((e[0] for e in entries), dtype=np.int64, count=len(entries))
        if not np.array_equal(times, log_ns):
            return None
        return cls(Path(storage.path), conns[0], channel, [(e[2], e[3]) for e in entries], log_ns)

    def read(self, i: int) -> memoryview | None:
        """The payload of frame ``i`` (a view of the dataset's buffer, valid until the next read), or None."""
        import struct

        pos, end = self.records[i]
        fh = self._fh
        try:
            fh.seek(pos)
            head = fh.read(_MCAP_MESSAGE_HEAD)
            if len(head) != _MCAP_MESSAGE_HEAD or head[0] != _MCAP_MESSAGE:
                return None
            size, cid, _, t = struct.unpack_from("<QHIQ", head, 1)
            n = size - 22
            if cid != self.channel or t != int(self.log_ns[i]) or n < 0 or pos + 9 + size > end:
                return None
            if len(self._buf) < n:
                self._buf = bytearray(n)
            view = memoryview(self._buf)[:n]
            if fh.readinto(view) != n:
                return None
        except OSError:
            return None
        return view

    def close(self) -> None:
        self._fh.close()


class _SqliteFrames:
    """The LiDAR messages of a rosbag2 sqlite3 file read with SQLite's incremental blob I/O
    (``sqlite3_blob_read``, through apsw on rosbags' own connection) into a buffer the dataset keeps: the
    blob goes from the memory-mapped file (:func:`_map_sqlite_storages`) into the buffer in one copy, where
    a query row copies it into SQLite's memory and again into ``bytes`` (0.13 ms against 0.30 ms for a 2.8 MB
    cloud). Only for a single storage file without compression; the row ids come from rosbags' own query
    (its SQL, with ``messages.id`` in place of ``messages.data``: the same plan, the same order), and
    :meth:`build` requires their timestamps to be exactly the index pass's record times. A read that fails
    (an ``apsw.Error``) returns None: the caller then reads through rosbags."""

    def __init__(self, storage, conn, rowids: list[int]) -> None:
        self.conn = conn
        self.rowids = rowids
        self._db = storage.dbconn
        self._blob = None
        self._buf = bytearray()

    @classmethod
    def build(cls, reader, topic: str, log_ns: np.ndarray) -> _SqliteFrames | None:
        found = _single_storage(reader, topic, "Sqlite3Reader")
        if found is None or getattr(found[0], "dbconn", None) is None:
            return None
        storage, conns = found
        ids = [c.id for c in storage.connections if c.topic == topic]
        if len(ids) != 1:
            return None
        rows = list(
            storage.dbconn.execute(
                "SELECT topics.id,messages.timestamp,messages.id FROM messages JOIN topics ON "
                "messages.topic_id=topics.id WHERE topics.id IN (?) ORDER BY timestamp",
                (ids[0],),
            )
        )
        times = np.fromiter((r[1] for r in rows), dtype=np.int64, count=len(rows))
        if not np.array_equal(times, log_ns):
            return None
        return cls(storage, conns[0], [int(r[2]) for r in rows])

    def read(self, i: int) -> memoryview | None:
        """The message of frame ``i`` (a view of the dataset's buffer, valid until the next read), or None."""
        import apsw

        try:
            if self._blob is None:
                self._blob = self._db.blob_open("main", "messages", "data", self.rowids[i], False)
            else:
                self._blob.reopen(self.rowids[i])
            n = self._blob.length()
            if len(self._buf) < n:
                self._buf = bytearray(n)
            view = memoryview(self._buf)[:n]
            self._blob.read_into(view)
        except apsw.Error:
            return None
        return view

    def close(self) -> None:
        blob, self._blob = self._blob, None
        if blob is not None:
            blob.close()


# ----------------------------------------------------------------------------------------------------
# the dataset


@dataclass(frozen=True)
class _Index:
    """What one pass over the bag gathered (everything except the LiDAR payloads)."""

    lidar_log_ns: np.ndarray
    lidar_stamp_ns: np.ndarray
    lidar_frame_id: str
    odom: dict[str, np.ndarray] | None
    odom_child: str
    gnss: dict[str, np.ndarray] | None
    tf_static: dict[tuple[str, str], np.ndarray]


def _frame_id(s: str) -> str:
    return str(s).lstrip("/")


class RosbagDataset(Dataset):
    """A ROS bag (module docstring): frames = the LiDAR messages, odometry from ``nav_msgs/Odometry``,
    priors from a priors CSV (by time) or ``sensor_msgs/NavSatFix``; no ground truth."""

    kind = "rosbag"
    clock = "posix"

    def __init__(self, info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> None:
        super().__init__(info, crs)
        self.source: Path = info.extra["source"]
        self.bag = info.path
        self.ros1 = info.extra.get("format") == "ros1"
        wanted = config.dataset.topics if config is not None else None
        self.topics = choose_topics(self.bag, info.extra["topics"], wanted)
        self.lidar_topic: str = self.topics["lidar"]
        self.lidar_type = info.extra["topics"][self.lidar_topic]
        self._reader = None
        self._iter = None
        self._next = -1
        self._fast: _McapFrames | _SqliteFrames | None = None
        self._fast_tried = False
        idx = self._index_pass()
        self._log_ns = idx.lidar_log_ns
        self._t = idx.lidar_stamp_ns.astype(np.float64) * 1e-9
        self.lidar_frame_id = idx.lidar_frame_id
        # the first frame is decoded now so that a cloud without x / y / z is an error of the run, not of
        # every frame
        self._first = self._read_scan(0)
        if self.lidar_type == "sensor_msgs/LaserScan":
            info.extra["sensor_bounds"] = self._laser_geometry(self._first)
        elif config is not None and config.sensor.profile is None:
            raise ConfigError(
                f"{self.bag}: topic {self.lidar_topic} (PointCloud2) does not say which LiDAR recorded it; "
                "pass --sensor with its box model (hdl64, cepton-vista, …)"
            )
        self._odom, self._odom_dt, self._odom_vel = self._odometry(idx)
        self._priors: dict[int, Prior] | None = None
        self._priors_source = ""
        if config is not None:
            self._priors = self._load_priors(config, idx)
        p = {"scan"}
        if self._odom is not None:
            p.add("odometry")
        if self._priors is not None:
            p.add("prior")
        self.provides = frozenset(p)

    # ---- the index pass

    def _connections(self, reader, topic: str | None):
        return [c for c in reader.connections if topic is not None and c.topic == topic]

    def _index_pass(self) -> _Index:
        # the reader the frames are then read with (one open of the bag, not one for the index and one for
        # the frames); closed when reading fails part way, so that the frames reopen it
        reader = self._open()
        lidar_c = self._connections(reader, self.lidar_topic)
        odom_c = self._connections(reader, self.topics.get("odom"))
        gnss_c = self._connections(reader, self.topics.get("gnss"))
        tf_c = [c for c in reader.connections if c.topic == "/tf_static" and _norm_type(c.msgtype) == TF_STATIC_TYPE]
        lidar_ids = {id(c) for c in lidar_c}
        odom_ids = {id(c) for c in odom_c}
        gnss_ids = {id(c) for c in gnss_c}
        log_ns: list[int] = []
        stamp_ns: list[int] = []
        odom_rows: list[tuple] = []
        odom_child = ""
        gnss_rows: list[tuple] = []
        tf: dict[tuple[str, str], np.ndarray] = {}
        frame_id = ""
        topic = self.lidar_topic
        try:
            for conn, t_ns, raw in reader.messages(connections=[*lidar_c, *odom_c, *gnss_c, *tf_c]):
                topic = conn.topic
                if id(conn) in lidar_ids:
                    if not log_ns:  # the LiDAR's frame id, from the first message's header
                        frame_id = _frame_id(reader.deserialize(memoryview(raw), conn.msgtype).header.frame_id)
                    s = raw_header_stamp_ns(raw, self.ros1)
                    log_ns.append(int(t_ns))
                    stamp_ns.append(s if s > 0 else int(t_ns))
                    continue
                msg = reader.deserialize(raw, conn.msgtype)
                if id(conn) in odom_ids:
                    pp, tw = msg.pose.pose, msg.twist.twist
                    odom_rows.append(
                        (
                            _stamp_ns(msg.header) or int(t_ns),
                            pp.position.x,
                            pp.position.y,
                            _quat_yaw(pp.orientation),
                            tw.linear.x,
                            tw.linear.y,
                            tw.angular.z,
                        )
                    )
                    odom_child = odom_child or _frame_id(msg.child_frame_id)
                elif id(conn) in gnss_ids:
                    gnss_rows.append(
                        (_stamp_ns(msg.header) or int(t_ns), msg.latitude, msg.longitude, msg.status.status)
                    )
                else:
                    for tr in msg.transforms:
                        key = (_frame_id(tr.header.frame_id), _frame_id(tr.child_frame_id))
                        tf[key] = _transform_matrix(tr.transform)
        except _read_errors() as exc:
            log.warning(
                "%s: reading stopped at topic %s after %d LiDAR frames (%s); the frames before are kept",
                self.bag,
                topic,
                len(log_ns),
                _reason(exc),
            )
            try:
                self.close()
            except _read_errors():
                pass
        if not log_ns:
            raise DatasetError(f"{self.bag}: topic {self.lidar_topic}: no readable LiDAR message")
        stamps = np.asarray(stamp_ns, dtype=np.int64)
        bad = np.flatnonzero(np.diff(stamps) <= 0)
        if len(bad):
            raise DatasetError(
                f"{self.bag}: topic {self.lidar_topic}: message {bad[0] + 1} has header.stamp "
                f"{stamps[bad[0] + 1] * 1e-9:.9f} s, not after the previous one's {stamps[bad[0]] * 1e-9:.9f} s "
                "(expected the LiDAR messages in time order)"
            )
        odom = None
        if odom_rows:
            a = np.asarray(sorted(odom_rows), dtype=np.float64)
            odom = {k: a[:, j] for j, k in enumerate(("t", "x", "y", "yaw", "vx", "vy", "wz"))}
            odom["t"] = np.asarray([r[0] for r in sorted(odom_rows)], dtype=np.int64) * 1e-9
        gnss = None
        g = [r for r in gnss_rows if r[3] >= 0 and np.isfinite(r[1]) and np.isfinite(r[2])]
        if g:
            g.sort()
            gnss = {
                "t": np.asarray([r[0] for r in g], dtype=np.int64) * 1e-9,
                "lat": np.asarray([r[1] for r in g], dtype=np.float64),
                "lon": np.asarray([r[2] for r in g], dtype=np.float64),
            }
        return _Index(np.asarray(log_ns, dtype=np.int64), stamps, frame_id, odom, odom_child, gnss, tf)

    # ---- per-frame reads

    def _open(self):
        if self._reader is None:
            self._reader = _open_reader(self.source, self.bag)
        return self._reader

    def close(self) -> None:
        """Close the bag (reopened on the next read)."""
        reader, self._reader, self._iter, self._next = self._reader, None, None, -1
        fast, self._fast, self._fast_tried = self._fast, None, False
        if fast is not None:
            fast.close()
        if reader is not None:
            reader.close()

    def _raw(self, i: int):
        """(connection, raw bytes) of LiDAR message ``i``: the open stream when frames are read in order,
        else a fresh one from the message's record time. Uncompressed single-file rosbag2 bags are read
        without rosbags' copies, in any order (:class:`_McapFrames`, :class:`_SqliteFrames`); any other bag,
        or a read there that finds something unexpected, goes through rosbags."""
        reader = self._open()
        if not self._fast_tried:
            self._fast_tried = True
            try:
                self._fast = _McapFrames.build(reader, self.lidar_topic, self._log_ns) or _SqliteFrames.build(
                    reader, self.lidar_topic, self._log_ns
                )
            except (OSError, ValueError, AttributeError, TypeError, *_read_errors()):
                self._fast = None
        if self._fast is not None:
            raw = self._fast.read(i)
            if raw is not None:
                return self._fast.conn, raw
            self._fast.close()
            self._fast, self._iter = None, None
        if self._iter is None or i != self._next:
            first = int(np.searchsorted(self._log_ns, self._log_ns[i], side="left"))
            conns = self._connections(reader, self.lidar_topic)
            self._iter = reader.messages(connections=conns, start=int(self._log_ns[i]))
            for _ in range(i - first):  # messages recorded at the same nanosecond before this one
                next(self._iter)
        conn, t_ns, raw = next(self._iter)
        if int(t_ns) != int(self._log_ns[i]):
            raise DatasetError(f"{self.bag}: topic {self.lidar_topic}: frame {i} not found at its record time")
        self._next = i + 1
        return conn, raw

    def _read_scan(self, i: int) -> Scan:
        where = f"{self.bag}: topic {self.lidar_topic}, frame {i}"
        try:
            conn, raw = self._raw(i)
            # a memoryview: rosbags' CDR deserialiser slices off the 4-byte encapsulation header, which on
            # ``bytes`` copies the whole message; on a memoryview it does not (``msg.data`` is then a view of
            # the storage's buffer either way)
            msg = self._reader.deserialize(memoryview(raw), conn.msgtype)
        except (StopIteration, *_read_errors()) as exc:
            self._iter = None
            raise DatasetError(f"{where}: cannot read the message ({_reason(exc)})") from None
        t = float(self._t[i])
        if self.lidar_type == "sensor_msgs/LaserScan":
            pts, r, a = laserscan_arrays(msg)
            return Scan(points=pts, timestamp_s=t, ranges=r, angles=a)
        pts, intensity = pointcloud2_arrays(msg, where)
        return Scan(points=pts, timestamp_s=t, intensity=intensity)

    def _laser_geometry(self, scan: Scan) -> dict:
        """Sensor-profile overrides from a LaserScan's geometry (beam angles, range limits)."""
        a = scan.angles
        step = float(np.rad2deg(np.median(np.diff(a)))) if len(a) > 1 else 1.0
        finite = scan.ranges[np.isfinite(scan.ranges)]
        return {
            "kind": "2d",
            "elevations_deg": (0.0,),
            "azimuth_min_deg": float(np.rad2deg(a[0])),
            "azimuth_max_deg": float(np.rad2deg(a[-1])),
            "azimuth_step_deg": step,
            "max_range_m": float(finite.max()) if len(finite) else 30.0,
            "azimuth_bound_deg": abs(step) / 2,
        }

    # ---- odometry

    def _odometry(self, idx: _Index):
        o = idx.odom
        if o is None or len(o["t"]) < 2:
            return None, None, None
        t = self._t
        half = 0.5 * self.frame_period
        inside = (t >= o["t"][0] - half) & (t <= o["t"][-1] + half)
        yaw_u = np.unwrap(o["yaw"])
        pose = np.column_stack(
            [
                interp_extrapolate(t, o["t"], o["x"]),
                interp_extrapolate(t, o["t"], o["y"]),
                wrap_angle(interp_extrapolate(t, o["t"], yaw_u)),
            ]
        )
        vel = np.column_stack([np.interp(t, o["t"], o[k]) for k in ("vx", "vy", "wz")])
        T = static_transform(idx.tf_static, idx.odom_child, idx.lidar_frame_id) if idx.odom_child else None
        if T is None:
            if idx.odom_child and idx.lidar_frame_id and idx.odom_child != idx.lidar_frame_id:
                log.warning(
                    "%s: no static transform %s → %s in /tf_static; odometry of %s is taken as the LiDAR's",
                    self.bag,
                    idx.odom_child,
                    idx.lidar_frame_id,
                    idx.odom_child,
                )
            mount = np.zeros(3)
        else:
            mount = se2_from_matrix(T)
        lidar = se2_compose(pose, mount)  # the LiDAR's pose in the odometry frame
        delta = np.full((len(t), 3), np.nan)
        delta[1:] = se2_compose(se2_inverse(lidar[:-1]), lidar[1:])
        delta[1:][~(inside[1:] & inside[:-1])] = np.nan
        dt = np.concatenate([[np.nan], np.diff(t)])
        v = np.vstack([np.full((1, 3), np.nan), 0.5 * (vel[1:] + vel[:-1])])
        return delta, dt, v

    # ---- priors

    @property
    def frame_period(self) -> float:
        """Median time between LiDAR frames (s); 0.1 s for a single frame."""
        return float(np.median(np.diff(self._t))) if len(self._t) > 1 else 0.1

    def _load_priors(self, config, idx: _Index) -> dict[int, Prior] | None:
        if config.prior.path is not None:
            path = Path(config.prior.path)
            self._priors_source = str(path)
            return match_priors(read_priors(path, self.crs), self._t, 0.5 * self.frame_period)
        if idx.gnss is not None:
            self._priors_source = f"{self.bag}: topic {self.topics['gnss']}"
            return navsat_priors(
                idx.gnss,
                self._t,
                self.crs,
                config.prior.pos_radius_m,
                float(np.deg2rad(config.prior.yaw_radius_deg)),
                max_gap_s=max(1.0, 3 * self.frame_period),
            )
        return None

    # ---- the Dataset interface

    @property
    def timestamps(self) -> np.ndarray:
        return self._t

    def __getitem__(self, index) -> Frame:
        n = len(self)
        try:
            i = operator.index(index)
        except TypeError:
            i = None
        if i is None or not (0 <= i < n):
            raise DatasetError(f"{self.bag}: frame {index!r} out of range (the bag has {n} frames, 0–{n - 1})")
        scan = self._first if (i == 0 and self._first is not None) else self._read_scan(i)
        if i == 0:
            self._first = None  # read once; later reads go to the bag
        prior = None
        if self._priors is not None:
            prior = self._priors.get(i)
            if prior is None:
                raise PriorError(
                    f"{self._priors_source}: no prior within {0.5 * self.frame_period:.3f} s of frame {i} "
                    f"(t = {self._t[i]:.6f} s)"
                )
        odom = None
        if self._odom is not None and i > 0 and np.isfinite(self._odom[i]).all():
            v = self._odom_vel[i]
            odom = Odometry(
                delta=self._odom[i].copy(),
                dt_s=float(self._odom_dt[i]),
                vf=float(v[0]),
                vl=float(v[1]),
                wu=float(v[2]),
            )
        return Frame(
            index=i,
            timestamp_s=float(self._t[i]),
            scan=scan,
            prior=prior,
            odometry=odom,
            extras={"topic": self.lidar_topic, "record_time_ns": int(self._log_ns[i])},
        )


def interp_extrapolate(t: np.ndarray, tp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp`` that continues the first / last segment's slope beyond the samples (instead of holding
    the end value): a LiDAR stamp a few ms before the first odometry message gets the motion of those ms."""
    out = np.interp(t, tp, fp)
    if len(tp) >= 2:
        lo, hi = t < tp[0], t > tp[-1]
        out[lo] = fp[0] + (t[lo] - tp[0]) * (fp[1] - fp[0]) / (tp[1] - tp[0])
        out[hi] = fp[-1] + (t[hi] - tp[-1]) * (fp[-1] - fp[-2]) / (tp[-1] - tp[-2])
    return out


def match_priors(priors: Sequence[Prior], t: np.ndarray, tol_s: float) -> dict[int, Prior]:
    """Priors by frame: for each frame time ``t[i]`` (s) the prior with the nearest ``timestamp_s``, when it
    is within ``tol_s``; its ``frame`` becomes i."""
    from dataclasses import replace

    if not priors:
        return {}
    pt = np.array([p.timestamp_s for p in priors], dtype=float)
    order = np.argsort(pt, kind="stable")
    pt = pt[order]
    j = np.clip(np.searchsorted(pt, t), 1, max(len(pt) - 1, 1))
    lo = np.clip(j - 1, 0, len(pt) - 1)
    hi = np.clip(j, 0, len(pt) - 1)
    best = np.where(np.abs(pt[lo] - t) <= np.abs(pt[hi] - t), lo, hi)
    ok = np.abs(pt[best] - t) <= tol_s
    return {int(i): replace(priors[int(order[best[i]])], frame=int(i)) for i in np.flatnonzero(ok)}


def navsat_priors(
    gnss: dict[str, np.ndarray],
    t: np.ndarray,
    crs: str,
    pos_radius_m: float,
    yaw_radius_rad: float,
    *,
    max_gap_s: float,
) -> dict[int, Prior]:
    """Priors from NavSatFix fixes at frame times ``t`` (s), with declared radii (module docstring).

    The fix is interpolated linearly in the map frame between the fixes around ``t[i]`` (frames farther than
    ``max_gap_s`` from a fix on either side get none); the yaw centre is the grid direction of the
    displacement between the fixes ``COURSE_WINDOW_S`` before and after (at least ``COURSE_BASELINE_M``
    apart, else the yaw radius is π). The position radius is enlarged by the scale factor like a priors
    CSV's (:mod:`~hybridloc_cli.datasets.priors`).
    """
    from ..maps.projection import scale_factor

    gt = gnss["t"]
    gx, gy = to_map(crs, gnss["lat"], gnss["lon"])
    gx, gy = np.asarray(gx, float), np.asarray(gy, float)
    j = np.searchsorted(gt, t)
    prev_gap = np.where(j > 0, t - gt[np.clip(j - 1, 0, len(gt) - 1)], np.inf)
    next_gap = np.where(j < len(gt), gt[np.clip(j, 0, len(gt) - 1)] - t, np.inf)
    exact = np.isclose(prev_gap, 0.0) | np.isclose(next_gap, 0.0)
    ok = (np.maximum(prev_gap, next_gap) <= max_gap_s) | exact
    x, y = np.interp(t, gt, gx), np.interp(t, gt, gy)
    xa, ya = np.interp(t - COURSE_WINDOW_S, gt, gx), np.interp(t - COURSE_WINDOW_S, gt, gy)
    xb, yb = np.interp(t + COURSE_WINDOW_S, gt, gx), np.interp(t + COURSE_WINDOW_S, gt, gy)
    moving = np.hypot(xb - xa, yb - ya) >= COURSE_BASELINE_M
    yaw = np.where(moving, np.arctan2(yb - ya, xb - xa), 0.0)
    yr = np.where(moving, yaw_radius_rad, np.pi)
    from ..maps.projection import to_wgs84

    lat, lon = to_wgs84(crs, x, y)
    k = np.atleast_1d(scale_factor(crs, lat, lon))
    r = pos_radius_m * np.maximum(k, 1.0)
    return {
        int(i): Prior(
            int(i), float(t[i]), float(x[i]), float(y[i]), float(wrap_angle(yaw[i])), float(r[i]), float(yr[i])
        )
        for i in np.flatnonzero(ok)
    }


def open_bag(info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> RosbagDataset:
    """Open a detected ROS bag (:func:`detect`)."""
    return RosbagDataset(info, config, crs, rng)


def bag_crs(info: DatasetInfo, config) -> str | None:
    """The UTM zone of the first prior (priors CSV) or the first NavSatFix fix; None when the bag has
    neither (then a map is needed)."""
    if config is not None and config.prior.path is not None:
        import pandas as pd

        try:
            row = pd.read_csv(config.prior.path, nrows=1)
            return utm_crs_for(float(row["lon"].iloc[0]), float(row["lat"].iloc[0]))
        except (OSError, KeyError, ValueError, IndexError, pd.errors.ParserError):
            raise PriorError(f"{config.prior.path}: cannot read lat, lon of its first row") from None
    wanted = config.dataset.topics if config is not None else None
    topic = choose_topics(info.path, info.extra["topics"], wanted).get("gnss")
    if topic is None:
        return None
    reader = _open_reader(info.extra["source"], info.path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if msg.status.status >= 0 and np.isfinite(msg.latitude) and np.isfinite(msg.longitude):
                return utm_crs_for(float(msg.longitude), float(msg.latitude))
    except _read_errors():
        return None
    finally:
        reader.close()
    return None


__all__ = [
    "RosbagDataset",
    "bag_source",
    "detect",
    "open_bag",
    "bag_crs",
    "parse_topics",
    "choose_topics",
    "pointcloud2_arrays",
    "laserscan_arrays",
    "match_priors",
    "navsat_priors",
]
