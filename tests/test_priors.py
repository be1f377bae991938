"""Priors CSV (DESIGN §3): conversion to the map frame, round trip, malformed rows; bounded GNSS priors."""

from __future__ import annotations

import numpy as np
import pytest

from hybridloc_cli.datasets.priors import (
    PRIOR_COLUMNS,
    dataset_priors,
    frame_range,
    gnss_priors,
    read_priors,
    write_priors,
)
from hybridloc_cli.errors import ConfigError, PriorError
from hybridloc_cli.maps.projection import meridian_convergence, scale_factor, to_map
from hybridloc_cli.types import Pose2, Prior, wrap_angle

CRS = "EPSG:32632"
HEADER = ",".join(PRIOR_COLUMNS)


def _csv(tmp_path, rows, header=HEADER, name="priors.csv"):
    p = tmp_path / name
    p.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return p


def _truth(n=50, t_step=0.1):
    x0, y0 = to_map(CRS, 48.98, 8.39)
    t = np.arange(n) * t_step
    poses = [Pose2(float(x0) + 8.0 * ti, float(y0) + 2.0 * ti, 0.25 + 0.01 * ti) for ti in t]
    return poses, t


def test_read_converts_heading_and_position(tmp_path):
    p = _csv(tmp_path, ["0,0.0,48.98,8.39,0.0,5.0,0.1", "1,0.1,48.98001,8.39002,1.0,5.0,0.1"])
    pr = read_priors(p, CRS)
    assert [q.frame for q in pr] == [0, 1]
    x, y = to_map(CRS, 48.98, 8.39)
    assert (pr[0].x, pr[0].y) == pytest.approx((float(x), float(y)), abs=1e-9)
    gamma = float(meridian_convergence(CRS, 48.98, 8.39))
    assert np.rad2deg(gamma) == pytest.approx(-0.46, abs=0.005)
    assert pr[0].yaw == pytest.approx(gamma, abs=1e-12)
    # at Karlsruhe k < 1: the radius is not shrunk
    assert pr[0].pos_radius_m == 5.0
    # the yaw radius grows by how much the convergence changes over the 5 m disc (tiny, but included)
    assert 0.1 < pr[0].yaw_radius_rad < 0.1 + 1e-5


def test_radius_enlarged_by_the_scale_factor_where_it_exceeds_one(tmp_path):
    # lon 4° E is 5° west of zone 32's central meridian: k ≈ 1.0012
    k = float(scale_factor(CRS, 49.0, 4.0))
    assert k > 1.001
    (pr,) = read_priors(_csv(tmp_path, ["3,0.3,49.0,4.0,0.0,5.0,0.1"]), CRS)
    assert pr.pos_radius_m == pytest.approx(5.0 * k, rel=1e-12)


def test_round_trip_never_shrinks(tmp_path):
    x, y = to_map(CRS, 48.98, 8.39)
    pri = [
        Prior(i, 0.1 * i, float(x) + i, float(y) - 2 * i, wrap_angle(3.1 + 0.01 * i), 4.0, 0.15)
        for i in range(5)
    ]
    path = write_priors(tmp_path / "p.csv", pri[::-1], CRS)
    assert path.read_text().splitlines()[0] == HEADER
    back = read_priors(path, CRS)
    for a, b in zip(pri, back, strict=True):
        assert a.frame == b.frame and a.timestamp_s == b.timestamp_s
        assert (b.x, b.y) == pytest.approx((a.x, a.y), abs=1e-6)
        assert wrap_angle(b.yaw - a.yaw) == pytest.approx(0.0, abs=1e-12)
        assert a.pos_radius_m <= b.pos_radius_m <= a.pos_radius_m * 1.001
        assert a.yaw_radius_rad <= b.yaw_radius_rad <= a.yaw_radius_rad + 1e-5
    # same priors, same bytes
    again = write_priors(tmp_path / "q.csv", pri, CRS)
    assert again.read_bytes() == path.read_bytes()


@pytest.mark.parametrize(
    ("rows", "line", "column"),
    [
        (["0,0.0,48.98,8.39,0.0,5.0,0.1", "1,0.1,48.98,8.39,nan,5.0,0.1"], 3, "yaw_rad"),
        (["0,0.0,48.98,8.39,0.0,-5.0,0.1"], 2, "pos_radius_m"),
        (["0,0.0,48.98,8.39,0.0,5.0,0.1", "", "1.5,0.1,48.98,8.39,0.0,5.0,0.1"], 4, "frame"),
        (["x,0.0,48.98,8.39,0.0,5.0,0.1"], 2, "frame"),
        (["0,0.0,48.98,8.39,0.0,5.0,-0.1"], 2, "yaw_radius_rad"),
        (["0,0.0,98.0,8.39,0.0,5.0,0.1"], 2, "lat"),
        (["0,0.0,48.98,,0.0,5.0,0.1"], 2, "lon"),
        (["0,zero,48.98,8.39,0.0,5.0,0.1"], 2, "timestamp_s"),
    ],
)
def test_bad_rows_name_file_line_and_column(tmp_path, rows, line, column):
    p = _csv(tmp_path, rows)
    with pytest.raises(PriorError) as e:
        read_priors(p, CRS)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and f"line {line}," in msg and f"column {column!r}" in msg


def test_missing_column_repeated_frame_empty_file(tmp_path):
    p = _csv(tmp_path, ["0,0.0,48.98,8.39,0.0,5.0"], header="frame,timestamp_s,lat,lon,yaw_rad,pos_radius_m")
    with pytest.raises(PriorError, match="missing column\\(s\\) yaw_radius_rad"):
        read_priors(p, CRS)
    p = _csv(tmp_path, ["0,0.0,48.98,8.39,0.0,5.0,0.1", "0,0.1,48.98,8.39,0.0,5.0,0.1"])
    with pytest.raises(PriorError, match="line 3, column 'frame': frame 0 repeats line 2"):
        read_priors(p, CRS)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(PriorError, match="empty file"):
        read_priors(tmp_path / "empty.csv", CRS)
    with pytest.raises(PriorError, match="not found"):
        read_priors(tmp_path / "missing.csv", CRS)
    p = _csv(tmp_path, [])
    with pytest.raises(PriorError, match="no prior rows"):
        read_priors(p, CRS)


def test_gnss_priors_contain_the_truth_are_correlated_and_seeded():
    poses, t = _truth(600)
    r, yr = 5.0, np.deg2rad(10.0)
    a = gnss_priors(poses, t, CRS, r, yr, np.random.default_rng(4))
    b = gnss_priors(poses, t, CRS, r, yr, np.random.default_rng(4))
    c = gnss_priors(poses, t, CRS, r, yr, np.random.default_rng(5))
    assert a == b and a != c
    e = np.array([[p.x - q.x, p.y - q.y] for p, q in zip(a, poses, strict=True)])
    ey = np.array([wrap_angle(p.yaw - q.yaw) for p, q in zip(a, poses, strict=True)])
    dist = np.hypot(e[:, 0], e[:, 1])
    rmap = np.array([p.pos_radius_m for p in a])
    assert (dist <= 0.98 * rmap).all() and (np.abs(ey) <= 0.98 * yr).all()
    assert rmap[0] == pytest.approx(r * float(scale_factor(CRS, 48.98, 8.39)), rel=1e-6)
    assert [p.frame for p in a] == list(range(600)) and a[7].timestamp_s == t[7]
    # a real error, not a constant offset nor white noise: wanders smoothly, correlated over tens of seconds
    assert dist.std() > 0.05 and np.ptp(e[:, 0]) > 0.3
    lag1 = np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]
    assert lag1 > 0.99
    assert np.mean(np.abs(np.diff(e[:, 0]))) < 0.05  # metres per 0.1 s


def test_gnss_priors_bound_over_many_seeds():
    poses, t = _truth(30)
    worst = 0.0
    for seed in range(200):
        pri = gnss_priors(poses, t, CRS, 2.0, 0.05, np.random.default_rng(seed))
        d = max(np.hypot(p.x - q.x, p.y - q.y) / p.pos_radius_m for p, q in zip(pri, poses, strict=True))
        worst = max(worst, d)
    assert 0.8 < worst <= 0.98


def test_gnss_priors_reject_nonpositive_bounds():
    poses, t = _truth(3)
    with pytest.raises(ConfigError, match="pos_radius_m > 0"):
        gnss_priors(poses, t, CRS, 0.0, 0.1, np.random.default_rng(0))


def test_dataset_priors_need_every_requested_frame(tmp_path, caplog):
    p = _csv(tmp_path, [f"{i},{0.1 * i},48.98,8.39,0.0,5.0,0.1" for i in (0, 1, 2, 4)])
    common = dict(
        truth=None,
        timestamps=np.arange(6) * 0.1,
        crs=CRS,
        pos_radius_m=5.0,
        yaw_radius_rad=0.1,
        rng=np.random.default_rng(0),
        source="drive",
    )
    got = dataset_priors(csv_path=p, frames=range(0, 3), **common)
    assert sorted(got) == [0, 1, 2, 4]
    with pytest.raises(PriorError, match="no prior for frame 3 \\(and 1 more\\)"):
        dataset_priors(csv_path=p, frames=range(0, 6), **common)
    assert dataset_priors(csv_path=None, frames=range(6), **common) is None
    # timestamps that do not match the frames are reported once
    late = _csv(tmp_path, [f"{i},{100 + i},48.98,8.39,0.0,5.0,0.1" for i in range(3)], name="late.csv")
    with caplog.at_level("WARNING"):
        dataset_priors(csv_path=late, frames=range(3), **common)
    assert sum("aligned by frame number" in r.message for r in caplog.records) == 1


def test_frame_range():
    assert frame_range(None, 10) == range(10)
    assert frame_range("2:5", 10) == range(2, 5)
    assert frame_range(":3", 10) == range(0, 3)
    assert frame_range("7:", 10) == range(7, 10)
    assert frame_range("5:50", 10) == range(5, 10)
    with pytest.raises(ConfigError, match="START:STOP"):
        frame_range("3-5", 10)
