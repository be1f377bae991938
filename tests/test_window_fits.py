"""A line that another candidate facade's window could have given is ambiguous between the two facades.

The failure it prevents (found on a simulated Kaiserslautern drive, where `hybrid-track` lost the truth for 18
frames): facade B's iHT takes a stronger wall A in its window, and facade C — hidden behind B — takes B's
wall, the only one in C's window. No two lines share boxes, so the shared-box rule saw nothing, and C's
stripe (9 m behind B's wall) excluded the truth. The window test names B in C's match: its constraint is the
union of C's and B's stripes, which contains the truth whichever of the two the wall is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from hybridloc_cli.geometry.interval import Interval
from hybridloc_cli.methods.hybrid.facades import facade_params
from hybridloc_cli.methods.hybrid.hough import LocalLine
from hybridloc_cli.methods.hybrid.localizer import _resolve_shared, _window_fits
from hybridloc_cli.types import Facades

DELTA = np.deg2rad(6.0)


def _facades(extra_normal_deg: float | None = None) -> Facades:
    """Walls facing a sensor at the origin (outward normal −x): A at x = 15.7 (long, strong), B at x = 13,
    C at x = 22 behind B; optionally D near B with its normal ``extra_normal_deg`` away from −x."""
    a1 = [(15.7, -1.0), (13.0, 8.0), (22.0, 8.0)]
    a2 = [(15.7, -12.0), (13.0, 0.0), (22.0, 2.0)]
    if extra_normal_deg is not None:
        a = np.pi + np.deg2rad(extra_normal_deg)
        u = np.array([-np.sin(a), np.cos(a)])  # along the wall, so that the outward normal is at angle a
        c = np.array([12.0, 4.0])
        a1.append(tuple(c - 3 * u))
        a2.append(tuple(c + 3 * u))
    fac = Facades(np.array(a1), np.array(a2), np.arange(len(a1))).with_bounds(2.5, DELTA)
    assert np.allclose(np.cos(fac.alpha[:3]), -1.0)  # the normals face the sensor
    return fac


def _line(facade: int, d: float, boxes: np.ndarray, alpha: float = np.pi) -> LocalLine:
    return LocalLine(facade, Interval(alpha - 0.01, alpha + 0.01), Interval(d - 0.2, d + 0.2),
                     boxes[[0, -1]], boxes, len(boxes), 8.0, boxes)


def _case(fac: Facades):
    """Boxes 0–149 on A's wall, 150–249 on B's; C sees none. Clusters (Eq. 4): A's holds its own boxes,
    B's the end of A's wall and its own, C's (and D's) B's boxes. Lines: A from A's wall, B from the part
    of A's wall in its cluster (the stronger wall in its window), C from B's wall."""
    ids = np.arange(len(fac))
    fp = facade_params(fac, ids, np.zeros(2))
    a_boxes, b_boxes = np.arange(0, 150), np.arange(150, 250)
    clusters = [a_boxes, np.arange(100, 250), b_boxes] + [b_boxes] * (len(fac) - 3)
    lines = [_line(0, -15.7, a_boxes), _line(1, -15.7, np.arange(100, 150)), _line(2, -13.0, b_boxes)]
    alpha_wins = fp.alpha - Interval(-np.deg2rad(1.5), np.deg2rad(1.5))
    n = len(fac)
    d_wins = Interval(np.array([-19.0, -17.0, -27.0, -17.0][:n]), np.array([-12.0, -9.0, -12.0, -9.0][:n]))
    return lines, [0, 1, 2], fp, alpha_wins, d_wins, clusters


def test_a_line_another_parallel_facade_could_have_given_names_that_facade():
    fac = _facades()
    lines, own, fp, aw, dw, clusters = _case(fac)
    fits = _window_fits(lines, own, fp, aw, dw, clusters, 250)
    assert [sorted(f.tolist()) for f in fits] == [[], [0], [1]]
    matches, dropped = _resolve_shared(lines, fac, 250, fits)
    by_line = {m.line.facade: set(m.facades) for m in matches}
    assert by_line[2] == {1, 2}, "C's line (from B's wall) must carry B's stripe too"
    assert dropped == 0
    # without the window test C's line names C alone — the wrong association the test guards against
    old, _ = _resolve_shared(lines, fac, 250)
    assert {m.line.facade: set(m.facades) for m in old}[2] == {2}


def test_a_line_a_non_parallel_facade_could_have_given_is_not_used():
    fac = _facades(extra_normal_deg=20.0)  # beyond 2 × 6° + 1°: not the same wall direction
    lines, own, fp, aw, dw, clusters = _case(fac)
    aw = Interval(aw.lo.copy(), aw.hi.copy())
    aw.lo[3], aw.hi[3] = fac.alpha[3] - 0.4, fac.alpha[3] + 0.4  # D's window reaches the line's direction
    fits = _window_fits(lines, own, fp, aw, dw, clusters, 250)
    assert 3 in fits[2].tolist()
    matches, dropped = _resolve_shared(lines, fac, 250, fits)
    assert 2 not in {m.line.facade for m in matches} and dropped >= 1


@pytest.mark.parametrize("change", ["cluster", "distance", "angle"])
def test_a_facade_that_could_not_have_given_the_line_is_not_named(change):
    fac = _facades()
    lines, own, fp, aw, dw, clusters = _case(fac)
    if change == "cluster":  # B's cluster holds under half of C's line's boxes
        clusters[1] = np.arange(100, 190)
    elif change == "distance":  # B's window stops short of the wall
        dw = Interval(dw.lo.copy(), dw.hi.copy())
        dw.lo[1] = -12.0
    else:  # B's window points elsewhere
        aw = Interval(aw.lo.copy() + 0.5, aw.hi.copy() + 0.5)
    fits = _window_fits(lines, own, fp, aw, dw, clusters, 250)
    assert 1 not in fits[2].tolist()


DATA = Path(os.environ.get("HYBRIDLOC_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
KL_OSM = DATA / "osm_kaiserslautern" / "kaiserslautern_cc.osm.gz"


@pytest.mark.skipif(not KL_OSM.exists() and os.environ.get("CI") != "true",
                    reason="Kaiserslautern OSM extract not available")
def test_tracked_sets_keep_the_truth_where_a_hidden_facade_took_a_visible_wall(tmp_path, capsys):
    """The drive where it happened (seed 0, kitti-osm map error, odometry noise 2 % + 2 cm / 0.1°): before the
    window test, `hybrid-track`'s set lost the truth at frame 4 (0.8 m outside) and kept it out to frame 21."""
    import pandas as pd
    from cli_helpers import run_cli
    from shapely import wkt
    from shapely.geometry import Point

    scen, out = tmp_path / "ko", tmp_path / "res"
    code, _, err = run_cli(capsys, "-q", "simulate", "--map", KL_OSM, "--sensor", "hdl64", "--map-error", "kitti-osm",
                           "--frames", "60", "--seed", "0", "--odometry-noise", "0.02,0.02,0.1", "--out", scen)
    assert code == 0, err
    config = Path(__file__).resolve().parents[1] / "hybridloc_cli" / "configs" / "paper_kitti_osm.yaml"
    code, _, err = run_cli(capsys, "-q", "run", scen, "--config", config, "--methods", "hybrid-track", "--frames",
                           "0:10", "--out", out)
    assert code == 0, err
    est = pd.read_csv(out / "hybrid-track" / "estimates.csv")
    assert (est.status == "ok").all()
    for _, row in est.iterrows():
        poly = wkt.loads(row.polygon_wkt)
        assert poly.distance(Point(row.gt_easting_m, row.gt_northing_m)) <= 1e-3, f"frame {row.frame}"
        assert (row.gt_yaw_rad - row.theta_lo_rad) % (2 * np.pi) <= row.theta_hi_rad - row.theta_lo_rad + 1e-9
