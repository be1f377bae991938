"""`hybridloc bench`: the output structure on 2 frames (not the timings), timing helpers, the label map."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import MapConfig, load_config
from hybridloc_cli.evaluation.bench import (
    TARGETS,
    label_building_map,
    render_text,
    target_rows,
    time_localizer,
)
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.base import Localizer, MethodContext
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.types import Estimate, Frame, Pose2, Scan


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


def _check_timing(t: dict, n: int, stages) -> None:
    assert t["frames_timed"] == n
    assert t["first_frame_s"] > 0
    for key in ("wall_s", "cpu_s"):
        st = t[key]
        assert st["n"] == n and set(st) == {"median", "mean", "p90", "n"}
        assert st["median"] > 0 and st["p90"] >= st["median"] and st["mean"] > 0
    assert set(t["stages_s"]) <= set(stages) and t["stages_s"]
    assert sum(t["status"].values()) == n


@pytest.mark.realdata
@pytest.mark.slow  # simulates a small city and an indoor drive and times every method: ~30 s
def test_bench_json_on_two_frames(real_data, capsys):
    code, out, err = _cli(["bench", "--format", "json", "--frames", "2", "--data", str(real_data), "--threads", "1"],
                          capsys)
    assert code == 0, err
    res = json.loads(out)
    assert set(res) >= {"machine", "settings", "suites", "targets", "seconds"}
    assert {"load_average_1min", "load_average_1min_end", "cpus"} <= set(res["machine"])
    assert res["settings"]["frames"] == 2 and res["settings"]["suites"] == ["kitti", "simulated", "indoor"]
    assert res["settings"]["threads"] == 1
    kitti = res["suites"]["kitti"]
    assert kitti["points_per_scan"] > 100_000  # the real HDL-64 scans
    assert kitti["map"]["facades"] > 10
    sim = res["suites"]["simulated"]
    for suite in (kitti, sim):
        assert set(suite["methods"]) == {"hybrid", "unbounded", "hybrid-track", "mcl", "ekf"}
        for m, t in suite["methods"].items():
            _check_timing(t, 2, METHODS[m].stages)
        # the tracker ran on consecutive frames with odometry: both timed frames started from the carried set
        assert suite["methods"]["hybrid-track"]["counts"]["propagated"] == 2
    indoor = res["suites"]["indoor"]
    assert "skipped" not in indoor and "failed" not in indoor, indoor
    ms = indoor["methods"]
    assert {"ekf_decoded", "ekf_step", "qr_detection", "amcl_10000", "ekf", "amcl", "iamcl"} <= set(ms)
    assert ms["ekf_decoded"]["step_excludes"] == ["camera"]
    assert ms["qr_detection"]["image_shape"] == [480, 640, 3] and ms["qr_detection"]["calls"] >= 1
    _check_timing(ms["amcl_10000"], 2, METHODS["amcl"].stages)
    for m in ("ekf", "amcl", "iamcl"):
        _check_timing(ms[m], 2, METHODS[m].stages)
    rows = {r["key"]: r for r in res["targets"]}
    assert set(rows) == {t.key for t in TARGETS}
    for r in rows.values():
        # every suite ran: every target has its measured median, compared with the budget where there is one
        # (the EKF step is a wall time minus the camera stage: it has no CPU time of its own)
        assert r["not_available"] is None and r["wall_median_s"] > 0, r
        assert (r["cpu_median_s"] is None) == (r["key"] == "indoor_ekf_step"), r
        if r["target_s"] is None:
            assert r["within_target"] is None and r["within_target_cpu"] is None
        else:
            assert r["within_target"] is (r["wall_median_s"] <= r["target_s"])
            cpu = r["cpu_median_s"]
            assert r["within_target_cpu"] is (None if cpu is None else cpu <= r["target_cpu_s"])
    for key, suite in (("hybrid_track", kitti), ("hybrid_track_sim", sim)):  # the tracker against hybrid's medians
        ref = suite["methods"]["hybrid"]
        assert rows[key]["relative_to"] == "hybrid"
        assert rows[key]["target_s"] == ref["wall_s"]["median"] and rows[key]["target_cpu_s"] == ref["cpu_s"]["median"]
    assert rows["hybrid"]["target_s"] == 0.025 and rows["hybrid"]["paper_s"] == 0.098
    assert rows["amcl_10k"]["target_s"] == 0.040 and rows["amcl_10k"]["paper_s"] == 0.112
    text = render_text(res)
    assert "Targets (median per frame / call, ms)" in text and "AMCL update at 10 000 particles" in text
    assert "t_hough" in text  # stages are listed under their method
    assert "iHT on 1 thread" in text


def test_a_crashing_suite_fails_the_bench_visibly(monkeypatch, capsys):
    """A suite that raises is reported as failed (not skipped) beside the others, and the command exits 1."""
    from hybridloc_cli.evaluation import bench as bench_mod

    def crash(*args, **kwargs):
        raise RuntimeError("boom in the indoor suite")

    monkeypatch.setattr(bench_mod, "_indoor_suite", crash)
    code, out, err = _cli(["-q", "bench", "--suites", "indoor", "--format", "json", "--frames", "1"], capsys)
    assert code == 1
    assert err.startswith("Error: bench: suite(s) failed: indoor: RuntimeError: boom") and err.count("\n") == 1
    res = json.loads(out)
    assert res["suites"]["indoor"]["failed"] == "RuntimeError: boom in the indoor suite"
    assert "skipped" not in res["suites"]["indoor"]
    rows = {r["key"]: r for r in res["targets"]}
    assert rows["amcl_10k"]["not_available"] == "suite failed: RuntimeError: boom in the indoor suite"
    assert "indoor: FAILED (RuntimeError: boom" in render_text(res)
    # the library returns the result when asked not to raise
    res = bench_mod.bench(frames=1, suites=["indoor"], raise_on_failure=False)
    assert "failed" in res["suites"]["indoor"]


def test_bench_rejects_unknown_names(capsys):
    code, _, err = _cli(["bench", "--suites", "nope"], capsys)
    assert code == 2 and "--suites" in err and "kitti, simulated, indoor" in err
    code, _, err = _cli(["bench", "--methods", "hybrid,nope"], capsys)
    assert code == 2 and "--methods" in err


def test_bench_says_not_available_without_the_data(tmp_path, capsys):
    code, out, _ = _cli(
        ["-q", "bench", "--suites", "kitti", "--data", str(tmp_path), "--format", "json"], capsys
    )
    res = json.loads(out)
    assert code == 0 and "velodyne not found" in res["suites"]["kitti"]["skipped"]
    rows = {r["key"]: r for r in res["targets"]}
    assert rows["hybrid"]["wall_median_s"] is None and "velodyne not found" in rows["hybrid"]["not_available"]
    assert rows["qr"]["not_available"] == "not run"
    assert "not available" in render_text(res)


class _Staged(Localizer):
    """Reports fixed stage times; the first frame is slow (an initialisation)."""

    name = "staged"
    stages = ("a", "camera")
    requires = frozenset({"scan"})

    def process(self, frame: Frame) -> Estimate:
        return Estimate(
            frame.index,
            frame.timestamp_s,
            "ok" if frame.index % 2 else "no_facades",
            stages={"a": 0.001 * frame.index, "camera": 5.0},
            extra={"reinit": int(frame.index in (0, 3))},
        )


def test_time_localizer_leaves_out_the_first_frame_and_reports_stages():
    ctx = MethodContext(load_config(None), get_profile("hdl64"), "local", frozenset({"scan"}))
    frames = [Frame(i, 0.1 * i, Scan(np.zeros((1, 3)), 0.1 * i)) for i in range(5)]
    t = time_localizer(_Staged, ctx, frames, repeat=2, exclude_stages=("camera",), counts=("reinit",))
    assert t["frames_timed"] == 8  # 2 passes × frames 1–4
    assert t["counts"] == {"reinit": 2}  # frame 3 of each pass; frame 0 is the untimed first one
    assert t["stages_s"]["a"]["median"] == pytest.approx(0.0025) and t["stages_s"]["a"]["n"] == 8
    assert t["stages_s"]["camera"]["mean"] == 5.0
    assert t["status"] == {"ok": 4, "no_facades": 4}
    # the step leaves the camera stage out of the wall time (negative here: the stage is fictitious)
    assert t["step_s"]["median"] == pytest.approx(t["wall_s"]["median"] - 5.0, abs=1e-3)


def test_label_map_has_the_labelled_wall_facing_the_sensor():
    """A labelled wall at x = 10 m (y −10…10) and an unlabelled one at x = −10 m: one facade, seen from the
    sensor, within a raster cell of the wall; points outside the height band are ignored."""
    y = np.arange(-10.0, 10.0, 0.05)
    z = np.arange(-1.0, 2.5, 0.25)  # 0.73–4.23 m above the ground under a 1.73 m sensor
    yy, zz = np.meshgrid(y, z)
    wall = np.column_stack([np.full(yy.size, 10.0), yy.ravel(), zz.ravel()])
    other = wall * [-1, 1, 1]
    high = wall + [0.0, 0.0, 10.0]  # above the band: a roof seen far up
    pts = np.concatenate([wall, other, high])
    labels = np.concatenate([np.full(len(wall), 50), np.zeros(len(other)), np.full(len(high), 50)]).astype(
        np.uint32
    )
    frames = [Frame(0, 0.0, Scan(pts, 0.0), truth=Pose2(500.0, 200.0, 0.0))]
    bmap = label_building_map(frames, [labels], "EPSG:32632", MapConfig(pos_bound_m=0.9, angle_bound_deg=3.5))
    f = bmap.facades
    assert bmap.crs == "EPSG:32632" and f.pos_bound_m == 0.9
    long = np.flatnonzero(f.length > 15.0)
    assert len(long) == 1
    k = long[0]
    assert np.allclose(f.normal[k], [-1.0, 0.0], atol=0.02)  # faces the sensor at x = 500
    assert abs(0.5 * (f.a1[k, 0] + f.a2[k, 0]) - 510.0) < 0.3
    assert f.length[k] == pytest.approx(20.0, abs=0.6)
    assert np.all(f.a1[:, 0] > 505.0)  # nothing from the unlabelled wall at x = 490


def test_bench_set_reaches_the_outdoor_suites_and_a_bad_key_is_one_line(capsys):
    """``bench --set KEY=VALUE`` passes the key to the outdoor suites (echoed in the JSON settings); a value
    without ``=`` is a one-line usage error naming ``--set``."""
    from cli_helpers import run_cli

    code, out, err = run_cli(capsys, "-q", "bench", "--suites", "simulated", "--methods", "hybrid", "--frames", "1",
                             "--format", "json", "--set", "hybrid.orientation_splits=2",
                             "--set", "odometry.yaw_bound_deg=0.2")
    assert code == 0, err
    res = json.loads(out)
    assert res["settings"]["overrides"] == {"hybrid.orientation_splits": 2, "odometry.yaw_bound_deg": 0.2}
    sim = res["suites"]["simulated"]
    assert "hybrid" in sim["methods"]
    # the drive's scenario.yaml declares its odometry bounds; as for `hybridloc run DIR`, a --set key wins
    assert sim["odometry_declared"] == {"trans_bound_frac": 0.02, "trans_bound_m": 0.02, "yaw_bound_deg": 0.1}
    assert sim["odometry_bounds"] == {"trans_bound_frac": 0.02, "trans_bound_m": 0.02, "yaw_bound_deg": 0.2,
                                      "yaw_bound_frac": 0.0, "yaw_bound_deg_per_m": 0.0}
    code, out, err = run_cli(capsys, "bench", "--suites", "simulated", "--set", "hybrid.orientation_splits")
    assert code == 2 and "--set" in err and "Traceback" not in err


@pytest.mark.slow  # simulates a 4-frame drive and times two methods on it: ~10 s
def test_bench_times_the_tracker_on_the_simulated_drive_beside_hybrid(capsys):
    """``--methods hybrid,hybrid-track`` on the simulated suite: both timed on the same consecutive frames; the
    tracker's frames after the first start from the set carried by the odometry (none re-initialised), its
    propagation is a stage of its own, and its target is hybrid's median of the same run."""
    from cli_helpers import run_cli

    code, out, err = run_cli(capsys, "-q", "bench", "--suites", "simulated", "--methods", "hybrid,hybrid-track",
                             "--frames", "3", "--threads", "1", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    sim = res["suites"]["simulated"]
    assert list(sim["methods"]) == ["hybrid", "hybrid-track"] and sim["frames_used"] == 4
    hyb, trk = sim["methods"]["hybrid"], sim["methods"]["hybrid-track"]
    _check_timing(hyb, 3, METHODS["hybrid"].stages)
    _check_timing(trk, 3, METHODS["hybrid-track"].stages)
    assert "counts" not in hyb
    assert trk["status"] == {"ok": 3}
    assert trk["counts"] == {"propagated": 3, "reinit": 0}
    assert trk["stages_s"]["propagate"]["n"] == 3 and trk["stages_s"]["propagate"]["median"] > 0
    assert {"hough", "polygon", "optimize"} <= set(trk["stages_s"])
    assert sim["odometry_declared"] == {"trans_bound_frac": 0.02, "trans_bound_m": 0.02, "yaw_bound_deg": 0.1}
    assert sim["odometry_bounds"] == {**sim["odometry_declared"], "yaw_bound_frac": 0.0, "yaw_bound_deg_per_m": 0.0}
    row = {r["key"]: r for r in res["targets"]}["hybrid_track_sim"]
    assert row["wall_median_s"] == trk["wall_s"]["median"] and row["cpu_median_s"] == trk["cpu_s"]["median"]
    assert row["target_s"] == hyb["wall_s"]["median"] and row["target_cpu_s"] == hyb["cpu_s"]["median"]
    assert row["within_target"] is (row["wall_median_s"] <= row["target_s"])
    text = render_text(res)
    assert "  hybrid-track  " in text and "t_propagate" in text
    assert "frames: propagated 3 of 3, reinit 0 of 3" in text
    assert "odometry bounds 2 % + 2 cm / 0.1° per step" in text


def test_a_relative_target_compares_with_the_other_methods_medians():
    """The tracker's target is hybrid's median of the same suite, wall against wall and CPU against CPU; without
    hybrid timed there is no reference (said so, not counted as met)."""

    def res(methods):
        return {"settings": {"suites": ["simulated"]}, "suites": {"simulated": {"methods": methods}}}

    def timing(wall, cpu):
        return {"wall_s": {"median": wall}, "cpu_s": {"median": cpu}}

    both = res({"hybrid": timing(0.020, 0.019), "hybrid-track": timing(0.021, 0.018)})
    rows = {r["key"]: r for r in target_rows(both)}
    r = rows["hybrid_track_sim"]
    assert (r["target_s"], r["target_cpu_s"]) == (0.020, 0.019)
    assert r["within_target"] is False and r["within_target_cpu"] is True
    assert rows["hybrid_sim"]["target_s"] == rows["hybrid_sim"]["target_cpu_s"] == 0.025  # absolute budgets stay
    assert rows["hybrid_track"]["not_available"] == "not run"  # the kitti suite
    alone = res({"hybrid-track": timing(0.021, 0.018)})
    r = {r["key"]: r for r in target_rows(alone)}["hybrid_track_sim"]
    assert r["target_s"] is None and r["within_target"] is None and r["not_available"] is None
    text = render_text({"machine": {"platform": "p", "cpus": 2, "load_average_1min": 0.1}, "seconds": 1.0,
                        **alone, "targets": target_rows(alone)})
    assert "no reference: hybrid not timed in this suite" in text
    assert "over target (CPU within)" in render_text(
        {"machine": {"platform": "p", "cpus": 2, "load_average_1min": 0.1}, "seconds": 1.0, **both,
         "targets": target_rows(both)})
