"""DESIGN §5 metrics on hand-made estimate files whose answers are known."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest
import shapely
from scipy import stats
from shapely.geometry import Polygon, box
from test_eval_support import E0, N0, rotated_rect, write_estimates, write_results

from hybridloc_cli.errors import ResultsError
from hybridloc_cli.evaluation.metrics import (
    METRIC_KEYS,
    evaluate,
    protection_radius,
    rectangle_radii,
    yaw_in_interval,
)


def _truth(i, x=E0, y=N0, yaw=0.0):
    return {"frame": i, "timestamp_s": 100.0 + i, "gt_easting_m": x, "gt_northing_m": y, "gt_yaw_rad": yaw}


def _square(cx=E0, cy=N0, h=1.0):
    return box(cx - h, cy - h, cx + h, cy + h)


# ------------------------------------------------------------------------------------------ containment
def test_yaw_interval_modulo_two_pi():
    lo, hi = 3.10, 3.20  # θ_hi > π
    assert yaw_in_interval(-3.13, lo, hi)  # −3.13 ≡ 3.153, just across −π
    assert yaw_in_interval(np.pi, lo, hi)
    assert not yaw_in_interval(3.0, lo, hi)
    assert not yaw_in_interval(-3.0, lo, hi)  # ≡ 3.283 > θ_hi
    assert yaw_in_interval(3.13, -3.20, -3.10)  # θ_lo < −π
    assert yaw_in_interval(1.0, -np.pi, np.pi) and yaw_in_interval(-2.5, 0.0, 2 * np.pi)
    assert yaw_in_interval(lo - 1e-12, lo, hi) and not yaw_in_interval(lo - 1e-6, lo, hi)
    assert not yaw_in_interval(np.nan, lo, hi) and not yaw_in_interval(0.0, np.nan, 1.0)
    got = yaw_in_interval(np.array([0.05, 0.5, -0.05]), np.array([0.0, 0.0, -0.1]), np.array([0.1, 0.1, 0.0]))
    assert got.tolist() == [True, False, True]


def test_containment_yaw_across_pi_tolerance_and_failed_frames(tmp_path):
    sq = _square()
    rows = [
        # yaw just across −π inside an interval with θ_hi > π: contained
        dict(_truth(0, yaw=-3.13), status="ok", polygon=sq, theta_lo_rad=3.10, theta_hi_rad=3.20),
        # the mirror case: θ_lo < −π, truth yaw just below +π
        dict(_truth(1, yaw=3.13), status="ok", polygon=sq, theta_lo_rad=-3.20, theta_hi_rad=-3.10),
        # position inside, yaw outside
        dict(_truth(2, yaw=3.0), status="ok", polygon=sq, theta_lo_rad=3.10, theta_hi_rad=3.20),
        # 0.5 mm outside the edge: within the 1 mm tolerance
        dict(_truth(3, x=E0 + 1.0005), status="ok", polygon=sq, theta_lo_rad=-0.1, theta_hi_rad=0.1),
        # 2 mm outside: not contained
        dict(_truth(4, x=E0 + 1.002), status="ok", polygon=sq, theta_lo_rad=-0.1, theta_hi_rad=0.1),
        # no set: a failed and an empty_set frame do not contain the truth but are scored
        dict(_truth(5), status="failed", message="boom"),
        dict(_truth(6), status="empty_set"),
        # no ground truth: not scored
        {
            "frame": 7,
            "timestamp_s": 107.0,
            "status": "ok",
            "polygon": sq,
            "theta_lo_rad": -1,
            "theta_hi_rad": 1,
        },
    ]
    for r in rows:
        if r["status"] == "ok":
            r.update(easting_m=E0, northing_m=N0, yaw_rad=r["theta_lo_rad"] + 0.01)
    m = evaluate(write_results(tmp_path, {"hybrid": rows})).methods["hybrid"]
    assert m.frames == 7 and m.frames_ok == 5 and m.frames_failed == 1 and m.frames_empty_set == 1
    assert m.containment_pct == pytest.approx(100.0 * 3 / 7)


def test_containment_is_none_for_methods_without_sets(tmp_path):
    rows = [dict(_truth(0), status="ok", easting_m=E0, northing_m=N0, yaw_rad=0.0)]
    m = evaluate(write_results(tmp_path, {"mcl": rows})).methods["mcl"]
    assert m.containment_pct is None and m.avg_small_side_radius_m is None and m.outside_feasible_pct is None
    assert m.rmse_translation_m == 0.0


# ------------------------------------------------------------------------------------------ errors
def test_rmse_is_root_mean_square_not_mean(tmp_path):
    offsets = [1.0, 1.0, 1.0, 5.0]
    rows = [
        dict(
            _truth(i),
            status="ok",
            easting_m=E0 + d * 0.6,
            northing_m=N0 + d * 0.8,
            yaw_rad=0.0,
            runtime_s=0.1,
        )
        for i, d in enumerate(offsets)
    ]
    rows.append(dict(_truth(4), status="failed", runtime_s=0.5))  # no estimate: not in the errors
    m = evaluate(write_results(tmp_path, {"unbounded": rows})).methods["unbounded"]
    assert m.rmse_translation_m == pytest.approx(math.sqrt(7.0))
    assert m.mean_translation_error_m == pytest.approx(2.0)
    assert m.median_translation_error_m == pytest.approx(1.0)
    assert m.max_translation_error_m == pytest.approx(5.0)
    assert m.frames == 5 and m.frames_with_estimate == 4
    assert m.mean_runtime_s == pytest.approx(0.18) and m.median_runtime_s == pytest.approx(0.1)


def test_orientation_errors_are_wrapped(tmp_path):
    rows = [
        dict(_truth(0, yaw=-3.1), status="ok", easting_m=E0, northing_m=N0, yaw_rad=3.1),  # 0.083 rad apart
        dict(_truth(1, yaw=0.2), status="ok", easting_m=E0, northing_m=N0, yaw_rad=0.1),
    ]
    m = evaluate(write_results(tmp_path, {"mcl": rows})).methods["mcl"]
    across = 2 * np.pi - 6.2
    assert m.max_orientation_error_deg == pytest.approx(np.rad2deg(0.1))
    assert m.mean_orientation_error_deg == pytest.approx(np.rad2deg((across + 0.1) / 2))


def test_mae_with_standard_error_cross_checked_with_scipy(tmp_path):
    ex = np.array([0.1, -0.2, 0.3, -0.4])
    ey = np.array([0.0, 0.5, -0.5, 1.0])
    rows = [
        dict(_truth(i), status="ok", easting_m=E0 + ex[i], northing_m=N0 + ey[i], yaw_rad=0.0, location=loc)
        for i, loc in enumerate(["A", "A", "B", "B"])
    ]
    met = evaluate(write_results(tmp_path, {"ekf": rows}, extra={"ekf": ("location",)}))
    m = met.methods["ekf"]
    assert m.mae_x_m == pytest.approx(0.25) and m.mae_y_m == pytest.approx(0.5)
    assert m.mae_x_se_m == pytest.approx(stats.sem(np.abs(ex)))
    assert m.mae_y_se_m == pytest.approx(stats.sem(np.abs(ey)))
    a, b = met.locations["ekf"]
    assert (a.location, a.frames, b.location) == ("A", 2, "B")
    assert a.mae_x_m == pytest.approx(0.15) and b.mae_y_m == pytest.approx(0.75)
    assert a.mae_x_se_m == pytest.approx(stats.sem([0.1, 0.2]))


# ------------------------------------------------------------------------------------------ set sizes
def test_min_area_rectangle_of_rotated_square_and_rectangle():
    sq = rotated_rect(E0, N0, 1.0, 1.0, np.deg2rad(30))  # axis-aligned envelope would be 1.366 per half
    rect = rotated_rect(E0, N0, 3.0, 1.0, np.deg2rad(25))
    seg = shapely.LineString([(E0, N0), (E0 + 3, N0 + 4)])
    small, large = rectangle_radii(np.array([sq, rect, seg, None], dtype=object))
    np.testing.assert_allclose(small[:3], [1.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(large[:3], [1.0, 3.0, 2.5], atol=1e-9)
    assert np.isnan(small[3]) and np.isnan(large[3])


def test_min_area_rectangle_matches_brute_force_rotation():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(25, 2)) * [4.0, 1.0]
    poly = shapely.MultiPoint(pts + [E0, N0]).convex_hull  # at UTM magnitudes, where GEOS loses precision
    small, large = rectangle_radii(np.array([poly], dtype=object))
    # independent: rotate the hull through 0..90° (the optimum has a side on a hull edge, so also test those)
    hull = np.asarray(poly.exterior.coords) - [E0, N0]
    edges = np.diff(hull, axis=0)
    angles = np.concatenate([np.arctan2(edges[:, 1], edges[:, 0]), np.linspace(0, np.pi / 2, 9001)])
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    u = hull[:, 0] * c + hull[:, 1] * s
    v = -hull[:, 0] * s + hull[:, 1] * c
    w = u.max(1) - u.min(1)
    h = v.max(1) - v.min(1)
    best = np.argmin(w * h)
    assert 4 * small[0] * large[0] == pytest.approx(w[best] * h[best], rel=1e-9)
    assert small[0] == pytest.approx(min(w[best], h[best]) / 2, rel=1e-9)


def test_set_size_and_orientation_radius_in_metrics(tmp_path):
    rows = [
        dict(
            _truth(0),
            status="ok",
            polygon=rotated_rect(E0, N0, 4.0, 1.0, 0.3),
            theta_lo_rad=-0.02,
            theta_hi_rad=0.04,
            easting_m=E0,
            northing_m=N0,
            yaw_rad=0.0,
        ),
        dict(
            _truth(1),
            status="no_facades",
            polygon=_square(h=5.0),
            theta_lo_rad=-0.1,
            theta_hi_rad=0.1,
            easting_m=E0,
            northing_m=N0,
            yaw_rad=0.0,
        ),
        dict(_truth(2), status="empty_set"),
    ]
    m = evaluate(write_results(tmp_path, {"hybrid": rows})).methods["hybrid"]
    assert m.avg_small_side_radius_m == pytest.approx((1.0 + 5.0) / 2)
    assert m.avg_large_side_radius_m == pytest.approx((4.0 + 5.0) / 2)
    assert m.avg_orientation_radius_deg == pytest.approx(np.rad2deg((0.03 + 0.1) / 2))
    assert m.frames_with_set == 2 and m.containment_pct == pytest.approx(200 / 3)


def test_protection_radius_is_farthest_vertex():
    poly = Polygon([(0, 0), (4, 0), (4, 3), (0, 3)])
    multi = shapely.MultiPolygon([box(0, 0, 1, 1), box(10, 0, 11, 1)])
    r = protection_radius(
        np.array([poly, multi, None], dtype=object), np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0])
    )
    np.testing.assert_allclose(r[:2], [5.0, math.hypot(11, 1)])
    assert np.isnan(r[2])


# ------------------------------------------------------------------------------------------ outside feasible
def test_outside_feasible_compares_with_the_hybrid_set(tmp_path):
    sq = _square()
    hyb = [
        dict(
            _truth(i),
            status="ok",
            polygon=sq,
            theta_lo_rad=-0.1,
            theta_hi_rad=0.1,
            easting_m=E0,
            northing_m=N0,
            yaw_rad=0.0,
        )
        for i in range(3)
    ]
    hyb.append(dict(_truth(3), status="empty_set"))
    ub = [
        dict(_truth(0), status="ok", easting_m=E0 + 0.5, northing_m=N0, yaw_rad=0.05),  # inside
        dict(_truth(1), status="ok", easting_m=E0 + 1.5, northing_m=N0, yaw_rad=0.0),  # position outside
        dict(_truth(2), status="ok", easting_m=E0, northing_m=N0, yaw_rad=0.3),  # yaw outside
        dict(
            _truth(3), status="ok", easting_m=E0 + 9, northing_m=N0, yaw_rad=0.0
        ),  # no hybrid set: not judged
    ]
    met = evaluate(write_results(tmp_path, {"hybrid": hyb, "unbounded": ub}))
    assert met.methods["unbounded"].outside_feasible_pct == pytest.approx(200 / 3)
    assert met.methods["unbounded"].outside_feasible_frames == 3
    assert met.methods["hybrid"].outside_feasible_pct == 0.0
    alone = evaluate(write_results(tmp_path / "alone", {"unbounded": ub})).methods["unbounded"]
    assert alone.outside_feasible_pct is None


# ------------------------------------------------------------------------------------------ stages, no truth
def test_runtime_per_stage_from_t_columns(tmp_path):
    rows = [
        dict(
            _truth(0),
            status="ok",
            easting_m=E0,
            northing_m=N0,
            yaw_rad=0.0,
            runtime_s=0.10,
            t_select_s=0.04,
            t_iht_s=0.05,
        ),
        dict(
            _truth(1),
            status="ok",
            easting_m=E0,
            northing_m=N0,
            yaw_rad=0.0,
            runtime_s=0.20,
            t_select_s=0.06,
            t_iht_s=None,
        ),
    ]
    met = evaluate(write_results(tmp_path, {"hybrid": rows}, stages={"hybrid": ("select", "iht")}))
    d = met.methods["hybrid"].to_dict()
    assert d["runtime_select_s"] == pytest.approx(0.05) and d["runtime_iht_s"] == pytest.approx(0.05)
    assert d["mean_runtime_s"] == pytest.approx(0.15)
    assert met.stages["hybrid"] == ("select", "iht")


def test_without_ground_truth_only_truth_free_metrics(tmp_path):
    rows = [
        {
            "frame": i,
            "timestamp_s": float(i),
            "status": "ok",
            "easting_m": E0,
            "northing_m": N0,
            "yaw_rad": 0.0,
            "theta_lo_rad": -0.1,
            "theta_hi_rad": 0.1,
            "polygon": _square(),
            "runtime_s": 0.1,
        }
        for i in range(3)
    ]
    met = evaluate(write_results(tmp_path, {"hybrid": rows}, run={"truth": "none"}))
    m = met.methods["hybrid"]
    assert m.frames == 3 and not m.has_ground_truth
    assert m.containment_pct is None and m.rmse_translation_m is None and m.mae_x_m is None
    assert m.avg_small_side_radius_m == pytest.approx(1.0) and m.mean_runtime_s == pytest.approx(0.1)


def test_json_has_design_keys_and_no_nan(tmp_path):
    rows = [dict(_truth(0), status="ok", easting_m=E0, northing_m=N0, yaw_rad=0.0, runtime_s=0.1)]
    met = evaluate(write_results(tmp_path, {"mcl": rows}))
    data = json.loads(met.to_json())  # allow_nan=False inside: NaN would raise
    assert set(METRIC_KEYS) <= set(data["methods"]["mcl"])
    assert data["methods"]["mcl"]["containment_pct"] is None


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("frame,timestamp_s,status\n0,1.0,ok\n", "missing column(s) easting_m"),
        (None, "line 3: status 'okay': expected one of ok, no_facades, empty_set, failed"),
        (None, "line 2: column easting_m: expected a number, got 'abc'"),
        (None, "frame 1: polygon_wkt is not valid WKT"),
        ("", "empty file"),
    ],
)
def test_malformed_estimates_raise_one_line_results_error(tmp_path, content, expected):
    path = tmp_path / "hybrid" / "estimates.csv"
    rows = [dict(_truth(0), status="ok", easting_m=E0, northing_m=N0), dict(_truth(1), status="ok")]
    write_results(tmp_path, {"hybrid": rows})
    if content is not None:
        path.write_text(content)
    elif "okay" in expected:
        path.write_text(path.read_text().replace("ok", "okay").replace("okay", "ok", 1))
    elif "abc" in expected:
        lines = path.read_text().splitlines()
        lines[1] = lines[1].replace(repr(E0), "abc", 1)
        path.write_text("\n".join(lines) + "\n")
    else:
        write_estimates(path, [rows[0], dict(rows[1], polygon="POLYGON ((0 0, 1 1")])
    with pytest.raises(ResultsError) as err:
        evaluate(tmp_path)
    msg = str(err.value)
    assert expected in msg and str(path) in msg and "\n" not in msg


def test_directory_without_estimates_is_a_results_error(tmp_path):
    write_results(tmp_path, {})
    with pytest.raises(ResultsError, match="no <method>/estimates.csv found"):
        evaluate(tmp_path)
    with pytest.raises(ResultsError, match="not a directory"):
        evaluate(tmp_path / "hybrid")
    (tmp_path / "hybrid").mkdir()
    with pytest.raises(ResultsError, match="no run.json"):
        evaluate(tmp_path / "hybrid")


def test_unfinished_last_line_and_resumed_duplicates(tmp_path, caplog):
    rows = [dict(_truth(i), status="ok", easting_m=E0 + i, northing_m=N0, yaw_rad=0.0) for i in range(3)]
    rows.append(dict(_truth(1), status="ok", easting_m=E0 + 0.5, northing_m=N0, yaw_rad=0.0))  # rewritten
    write_results(tmp_path, {"mcl": rows})
    path = tmp_path / "mcl" / "estimates.csv"
    with path.open("a") as f:
        f.write("4,104.0,o")  # a row cut by a crash
    with caplog.at_level(logging.WARNING):
        met = evaluate(tmp_path)
    m = met.methods["mcl"]
    assert m.frames == 3
    assert met.per_frame["mcl"]["err_t_m"].tolist() == pytest.approx([0.0, 0.5, 2.0])
    assert "unfinished last line" in caplog.text and "more than once" in caplog.text


def test_reads_what_the_runners_writer_writes(tmp_path):
    """Round trip through results.EstimatesWriter: the run's own files evaluate to the known answers."""
    from hybridloc_cli.results import EstimatesWriter
    from hybridloc_cli.types import Estimate, Pose2

    write_results(tmp_path, {})
    poly = rotated_rect(E0, N0, 3.0, 1.0, 0.4)
    with EstimatesWriter(tmp_path / "hybrid" / "estimates.csv", ("select",)) as w:
        w.write(
            Estimate(0, 1.0, "ok", E0 + 0.3, N0 - 0.4, 3.1, 3.0, 3.3, poly, 0.09, {"select": 0.04}),
            Pose2(E0, N0, -3.1),
        )
        w.write(Estimate(1, 1.1, "failed", runtime_s=0.01, message="boom\nsecond line"), Pose2(E0, N0, 0.0))
    met = evaluate(tmp_path)
    m = met.methods["hybrid"]
    assert (m.frames, m.frames_ok, m.frames_failed) == (2, 1, 1)
    assert m.containment_pct == pytest.approx(50.0)  # −3.1 ≡ 3.183 ∈ [3.0, 3.3]
    assert m.rmse_translation_m == pytest.approx(0.5)
    assert m.avg_small_side_radius_m == pytest.approx(1.0, abs=1e-6)
    assert m.to_dict()["runtime_select_s"] == pytest.approx(0.04)


def test_a_set_method_with_only_empty_sets_has_zero_containment(tmp_path):
    rows = [dict(_truth(i), status="empty_set", runtime_s=0.1) for i in range(3)]
    m = evaluate(write_results(tmp_path, {"hybrid": rows})).methods["hybrid"]
    assert m.containment_pct == 0.0 and m.frames_empty_set == 3
    assert m.avg_small_side_radius_m is None and m.rmse_translation_m is None
