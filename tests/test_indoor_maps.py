"""Occupancy grids (ROS map_server, Wean .dat, grids built from scans), walls → facades, landmark files."""

from __future__ import annotations

import gzip
import logging

import cv2
import numpy as np
import pytest
from shapely.geometry import Point

from hybridloc_cli.errors import MapFormatError
from hybridloc_cli.maps.landmarks import (
    CornerLandmark,
    LandmarkMap,
    QRLandmark,
    read_landmarks,
    write_landmarks,
)
from hybridloc_cli.maps.occupancy import (
    OccupancyGrid,
    build_from_scans,
    occupancy_to_building_map,
    rasterize_segments,
    read_occupancy,
    read_ros_map,
    read_wean_map,
    walls_to_building_map,
    write_ros_map,
)


def _write_map(tmp_path, img: np.ndarray, **meta) -> object:
    cv2.imwrite(str(tmp_path / "m.pgm"), img)
    lines = {
        "image": "m.pgm",
        "resolution": 0.1,
        "origin": [1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        **meta,
    }
    import yaml

    (tmp_path / "m.yaml").write_text(yaml.safe_dump(lines))
    return tmp_path / "m.yaml"


def test_map_server_trinary_semantics_and_frames(tmp_path):
    img = np.full((4, 6), 205, np.uint8)  # unknown
    img[0, :] = 0  # top image row: occupied, the largest y
    img[3, :] = 254  # bottom row: free
    img[1, 0] = 100  # p = 0.61: unknown under trinary
    g = read_ros_map(_write_map(tmp_path, img))
    assert g.shape == (4, 6) and g.resolution_m == 0.1 and g.origin == (1.0, -2.0, 0.0)
    # row 0 of the grid is the lowest y = the image's bottom row
    assert g.free[0].all() and g.occupied[3].all()
    assert g.unknown[2].all() and g.unknown[2, 0]
    assert np.isnan(g.prob[2, 0])
    assert g.trinary()[3, 0] == 100 and g.trinary()[0, 0] == 0 and g.trinary()[1, 3] == -1
    # cell centres / lookup in the map frame: origin is the lower-left corner of cell (0, 0)
    assert g.cell_to_world(0, 0) == pytest.approx([1.05, -1.95])
    r, c = g.world_to_cell(np.array([[1.59, -1.61]]))
    assert (r[0], c[0]) == (3, 5)
    assert g.bounds == pytest.approx((1.0, -2.0, 1.6, -1.6))


def test_map_server_negate_scale_and_raw(tmp_path):
    img = np.array([[10, 128, 250]], np.uint8)
    g = read_ros_map(_write_map(tmp_path, img, negate=1))  # p = v / 255
    assert g.free[0, 0] and g.occupied[0, 2]
    g = read_ros_map(_write_map(tmp_path, img, mode="scale"))
    assert g.prob[0, 1] == pytest.approx((255 - 128) / 255, abs=1e-6)  # kept, not unknown
    g = read_ros_map(_write_map(tmp_path, np.array([[0, 100, 250]], np.uint8), mode="raw"))
    assert g.prob[0, 0] == 0.0 and g.prob[0, 1] == 1.0 and np.isnan(g.prob[0, 2])


def test_map_server_errors_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("image: m.pgm\nresolution: 0.05\n")
    with pytest.raises(MapFormatError, match="lacks 'origin'"):
        read_ros_map(p)
    p.write_text("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError, match="must be numbers"):
        read_ros_map(p)
    p.write_text("image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError, match="cannot read the map image"):
        read_ros_map(p)
    with pytest.raises(MapFormatError, match="mode 'fancy'"):
        read_ros_map(_write_map(tmp_path, np.zeros((2, 2), np.uint8), mode="fancy"))
    q = tmp_path / "x.txt"
    q.write_text("hello")
    with pytest.raises(MapFormatError, match="not an occupancy map"):
        read_occupancy(q)


def test_write_read_round_trip(tmp_path):
    prob = np.full((5, 7), np.nan, np.float32)
    prob[1:4, 1:6] = 0.0
    prob[0, :] = 1.0
    g = OccupancyGrid(prob, 0.05, (-1.0, 2.0, 0.0))
    back = read_ros_map(write_ros_map(g, tmp_path / "out.yaml"))
    assert back.shape == g.shape and back.origin == g.origin and back.resolution_m == 0.05
    assert (back.occupied == g.occupied).all() and (back.free == g.free).all()


def _room_grid():
    """A 4 m × 3 m room with a 0.5 m pillar, walls rasterised as the simulator does."""
    from shapely.geometry import box

    from hybridloc_cli.simulation.indoor_world import wall_segments

    free = box(0, 0, 4, 3).difference(box(2.0, 1.0, 2.5, 1.5))
    a1, a2 = wall_segments(free)
    return free, rasterize_segments(a1, a2, (-0.5, -0.5, 4.5, 3.5), 0.05, free_polygons=free)


def test_walls_to_facades_face_free_space_and_lie_on_the_walls():
    free, g = _room_grid()
    bm = walls_to_building_map(g, min_segment_length_m=0.3)
    f = bm.facades
    assert bm.crs == "local" and len(f) >= 8
    mid = (f.a1 + f.a2) / 2
    # a point 10 cm along the outward normal is in free space for every wall the robot can see
    probe = mid + 0.1 * f.normal
    seen = np.array([free.contains(Point(p)) for p in probe])
    # the room's inner walls (4) and the pillar's outer faces (4) are seen from free space
    assert seen.sum() >= 8
    # those segments lie on the true wall surface (the free-space boundary) within a cell
    d = np.array(
        [
            free.exterior.distance(Point(p))
            if free.exterior.distance(Point(p)) < 0.2
            else min(r.distance(Point(p)) for r in free.interiors)
            for p in mid[seen]
        ]
    )
    assert np.max(d) < 0.03


def test_occupancy_to_building_map_sets_bounds():
    from hybridloc_cli.config import MapConfig

    _, g = _room_grid()
    bm = occupancy_to_building_map(g, MapConfig(pos_bound_m=0.05, angle_bound_deg=1.0))
    assert bm.facades.pos_bound_m == 0.05 and bm.facades.angle_bound_rad == pytest.approx(np.deg2rad(1.0))


def test_build_from_scans_recovers_a_room():
    from shapely.geometry import box

    from hybridloc_cli.simulation.indoor_world import cast_rays, wall_segments

    free = box(0, 0, 6, 4)
    a1, a2 = wall_segments(free)
    ang = np.deg2rad(np.arange(-180, 180, 1.0))
    poses = np.array([[1.5, 1.5, 0.0], [3.0, 2.0, 0.5], [4.5, 2.5, 1.0]])
    ranges = np.array(
        [cast_rays(p[:2], np.c_[np.cos(p[2] + ang), np.sin(p[2] + ang)], a1, a2)[0] for p in poses]
    )
    g = build_from_scans(poses, ranges, ang, resolution_m=0.05)
    wall_xy = g.wall_points()
    # every wall cell is on the room's boundary; the interior is free
    assert np.all(np.array([free.exterior.distance(Point(p)) for p in wall_xy[::10]]) < 0.06)
    r, c = g.world_to_cell(np.array([[3.0, 2.0]]))
    assert g.free[r[0], c[0]]


def test_landmarks_yaml_and_csv_round_trip(tmp_path):
    lm = LandmarkMap(
        qr=(QRLandmark("QR1", 1.0, 2.0, np.deg2rad(-90), 0.45, 0.3), QRLandmark("Q two", 3.0, 4.5, 0.0)),
        corners=(CornerLandmark("C1", 1.2, 2.0, np.deg2rad(45.0)), CornerLandmark("C2", 0.0, 0.0)),
    )
    for name in ("lm.yaml", "lm.csv"):
        back = read_landmarks(write_landmarks(lm, tmp_path / name))
        assert [q.id for q in back.qr] == ["QR1", "Q two"]
        assert back.qr[0].normal == pytest.approx(np.deg2rad(-90)) and back.qr[0].size_m == 0.3
        assert (
            back.corners[0].bisector == pytest.approx(np.deg2rad(45.0)) and back.corners[1].bisector is None
        )
        assert back.nearest_corner((1.1, 2.1)) == 0


def test_landmark_file_errors(tmp_path):
    p = tmp_path / "l.csv"
    p.write_text("kind,id,x_m,y_m,normal_deg,z_m,size_m\nqr,Q1,1.0,abc,0,,\n")
    with pytest.raises(MapFormatError, match="line 2: y_m = 'abc'"):
        read_landmarks(p)
    p.write_text("kind,id,x_m,y_m,normal_deg,z_m,size_m\nlamp,Q1,1.0,2.0,0,,\n")
    with pytest.raises(MapFormatError, match="kind 'lamp'"):
        read_landmarks(p)
    p.write_text("kind,id,x_m,y_m,normal_deg\nqr,Q1,1,2,0\nqr,Q1,3,4,0\n")
    with pytest.raises(MapFormatError, match="duplicate QR ids"):
        read_landmarks(p)
    y = tmp_path / "l.yaml"
    y.write_text("format: something-else\n")
    with pytest.raises(MapFormatError, match="format: hybridloc-landmarks"):
        read_landmarks(y)
    y.write_text("format: hybridloc-landmarks\nqr_codes:\n  - {id: Q1, x: 1, y: 2}\n")
    with pytest.raises(MapFormatError, match=r"qr_codes\[0\]: missing 'normal_deg'"):
        read_landmarks(y)


# ---- the real maps -------------------------------------------------------------------------------------
def test_willow_walls_survive_thresholding(real_data, caplog):
    with caplog.at_level(logging.WARNING):
        g = read_occupancy(real_data / "willow_garage_map_turtlebot" / "willow-2010-02-18-0.10.yaml")
    assert g.shape == (608, 566) and g.resolution_m == pytest.approx(0.1) and g.origin == (0.0, 0.0, 0.0)
    # under the YAML's occupied_thresh 0.65 almost nothing is a wall; the resampled-map rule keeps the grey
    # walls
    assert g.occupied.sum() < 1000
    assert g.wall_thresh == pytest.approx(0.25) and g.walls.sum() == 8635
    assert "map resampled" in caplog.text
    bm = g.to_building_map()
    assert len(bm.facades) > 500 and bm.facades.length.sum() > 500.0
    # an explicit wall threshold wins
    g2 = read_ros_map(
        real_data / "willow_garage_map_turtlebot" / "willow-2010-02-18-0.10.yaml", wall_thresh=0.65
    )
    assert g2.walls.sum() == g2.occupied.sum()


def test_fetch_map(real_data):
    g = read_occupancy(real_data / "fetch_office_map_4_26_15" / "4_26_15.yaml")
    assert g.shape == (1146, 1029) and g.resolution_m == pytest.approx(0.05)
    assert g.origin == pytest.approx((-25.367399, -15.544381, 0.0))
    assert g.wall_thresh == 0.65  # crisp walls: the YAML thresholds are kept
    assert 32_000 < g.occupied.sum() < 34_000 and g.free.sum() > 370_000
    assert g.bounds == pytest.approx((-25.367399, -15.544381, -25.367399 + 51.45, -15.544381 + 57.3))


def test_wean_map_stores_p_free(real_data):
    g = read_wean_map(real_data / "cmu_wean_hall_mcl" / "wean.dat.gz")
    assert g.shape == (800, 800) and g.resolution_m == pytest.approx(0.1) and g.format == "wean-dat"
    # corridors (stored ≥ 0.9) are free, thin wall outlines (stored ≤ 0.1) occupied, −1 unknown
    assert g.free.sum() > 40_000 and 15_000 < g.occupied.sum() < 25_000
    assert np.isnan(g.prob).sum() == 466_143
    with gzip.open(real_data / "cmu_wean_hall_mcl" / "wean.dat.gz", "rt") as fh:
        assert "robot_specifications" in fh.readline()


@pytest.mark.slow
def test_wean_orientation_against_the_laser_data(real_data):
    """The Wean map as read (file line i = row 799 − i, the course's own reader) explains the scans of both
    logs far better than its mirror image: global AMCL over the whole map in each, mean per-beam
    log-likelihood at the estimate after convergence (measured over 3 seeds: robotdata1 −0.31 vs −0.61 to
    −0.66, robotdata3 −0.10 vs −0.37 to −0.51; docs/indoor.md "Wean")."""
    from dataclasses import replace

    from hybridloc_cli.config import build_config
    from hybridloc_cli.evaluation.runner import method_seed, prepare
    from hybridloc_cli.methods import MethodContext
    from hybridloc_cli.methods.amcl import AMCLLocalizer

    d = real_data / "cmu_wean_hall_mcl"
    for log in ("robotdata1", "robotdata3"):
        inp = prepare(d / f"{log}.log.gz", build_config({"map": {"path": str(d / "wean.dat.gz")}}))
        g = inp.context.occupancy
        frames = [inp.dataset[i] for i in inp.frames]
        score = {}
        for name, grid in (("as-read", g), ("mirrored", replace(g, prob=g.prob[::-1].copy()))):
            loc = AMCLLocalizer(MethodContext(**{**inp.context.__dict__, "occupancy": grid}), method_seed(0, "amcl"))
            est = [loc.process(f) for f in frames]
            c = next(i for i, e in enumerate(est) if e.extra["converged"])
            score[name] = float(np.mean([e.extra["beam_ll"] for e in est[c:]]))
        assert score["as-read"] > score["mirrored"] + 0.2, (log, score)


def test_wall_lines_are_the_straight_walls_of_a_dashed_grid():
    """A grid built from a few sparse scans (3° beams up to 7 m away: dashed walls) gives, with
    ``map.occupancy_walls: lines``, the room's walls as long facades on their inner faces (within a cell),
    facing the room — the traced contours give twice as many pieces."""
    from shapely.geometry import box

    from hybridloc_cli.config import MapConfig
    from hybridloc_cli.simulation.indoor_world import cast_rays, wall_segments

    free = box(0, 0, 8, 5)
    a1, a2 = wall_segments(free)
    ang = np.deg2rad(np.arange(-180, 180, 3.0))
    poses = np.column_stack([np.linspace(1.5, 6.5, 8), 2.5 + 0.6 * np.sin(np.arange(8)), 0.4 * np.arange(8)])
    ranges = np.array(
        [cast_rays(p[:2], np.c_[np.cos(p[2] + ang), np.sin(p[2] + ang)], a1, a2)[0] for p in poses]
    )
    g = build_from_scans(poses, ranges, ang, resolution_m=0.05)
    lines = occupancy_to_building_map(g, MapConfig(occupancy_walls="lines")).facades
    contours = occupancy_to_building_map(g, MapConfig()).facades
    assert len(lines) <= 6 and len(contours) >= 2 * len(lines)
    for p, q in zip(a1, a2, strict=True):  # each of the 4 walls: covered by facades on its line, facing inwards
        u = (q - p) / np.linalg.norm(q - p)
        n_in = np.array([-u[1], u[0]]) if free.contains(Point(*(0.5 * (p + q) + 0.1 * np.array([-u[1], u[0]])))) \
            else np.array([u[1], -u[0]])
        on = [k for k in range(len(lines)) if abs(float(lines.normal[k] @ n_in)) > np.cos(np.deg2rad(1.0))
              and abs(float((0.5 * (lines.a1[k] + lines.a2[k]) - p) @ n_in)) < 0.06]
        assert on, (p, q)
        assert all(lines.normal[k] @ n_in > 0 for k in on)  # the outward normal points into the room
        # the walls' ends near the corners may be cut by the crossing wall's cells: most of each wall is covered
        covered = sum(float(lines.length[k]) for k in on)
        assert covered > 0.8 * np.linalg.norm(q - p), (p, q, covered)
