"""``hybridloc simulate`` on the command line: options reach the scenario, bad values name the option, and
the real OSM / CityGML maps of ../shared/data drive the simulator."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from hybridloc_cli.cli.main import cli, main
from hybridloc_cli.config.simulation import load_simulation_config
from hybridloc_cli.simulation.maperror import facade_errors
from hybridloc_cli.simulation.simulate import build_scenario

SMALL = {"city": {"blocks_x": 2, "blocks_y": 2}, "clutter": {"moving_vehicle_probability": 0.0}}


@pytest.fixture()
def small_config(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(yaml.safe_dump(SMALL))
    return p


def test_options_reach_the_scenario(tmp_path, small_config):
    out = tmp_path / "sc"
    args = [
        "-q",
        "simulate",
        "--procedural",
        "--out",
        str(out),
        "--frames",
        "2",
        "--sensor",
        "cepton-vista",
        "--map-error",
        "lod2",
        "--prior-radius",
        "3",
        "--prior-yaw-deg",
        "4",
        "--seed",
        "5",
        "--outliers",
        "0.01",
        "--noise-fraction",
        "0.5",
        "--speed-range",
        "6:7",
        "--anchor",
        "48.1,11.5",
        "--config",
        str(small_config),
    ]
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    spec = yaml.safe_load((out / "scenario.yaml").read_text())
    assert spec["sensor"] == "cepton-vista" and spec["frames"] == 2 and spec["seed"] == 5
    assert spec["map_error"] == {"model": "lod2", "pos_bound_m": 0.9, "angle_bound_deg": 3.5}
    assert spec["prior_bounds"] == {"pos_radius_m": 3.0, "yaw_radius_deg": 4.0}
    assert spec["map_crs"] == "EPSG:32632"  # Munich, 11.5 E: UTM 32N
    sim = spec["simulation"]
    assert sim["noise"]["outlier_fraction"] == 0.01 and sim["noise"]["noise_fraction"] == 0.5
    assert sim["trajectory"]["speed_range_mps"] == [6.0, 7.0] and sim["city"]["blocks_x"] == 2
    stats = yaml.safe_load((out / "statistics.yaml").read_text())
    assert stats["outliers"] == pytest.approx(0.01 * stats["returns"], abs=2)
    # the scenario itself is a valid --config: it reproduces the parameters
    assert load_simulation_config(out / "scenario.yaml").model_dump(mode="json") == sim


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--speed-range", "9:3"], "--speed-range"),
        (["--speed-range", "fast"], "--speed-range"),
        (["--noise-fraction", "1.0"], "--noise-fraction"),
        (["--outliers", "-0.1"], "--outliers"),
        (["--anchor", "95,8"], "--anchor"),
        (["--map-error", "bad"], "--map-error"),
        (["--map", "/no/such/map.osm"], "--map"),
    ],
)
def test_bad_options_name_the_option(tmp_path, args, option):
    res = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path / "x"), *args])
    assert res.exit_code == 2
    assert option in res.output


def test_bad_config_is_one_error_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("noise: {outlier_fraction: 0.9}\n")
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--out", str(tmp_path / "x"), "--config", str(bad)])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("Error:") and "noise.outlier_fraction" in err[0]


@pytest.mark.realdata
def test_citygml_lod2_walls_as_they_are(real_data, tmp_path):
    gml = real_data / "citygml_karlsruhe_g3m" / "lindenallee_kranichweg_v1.gml"
    out = tmp_path / "gml"
    res = CliRunner().invoke(
        cli,
        [
            "-q",
            "simulate",
            "--map",
            str(gml),
            "--map-crs",
            "EPSG:31467",
            "--out",
            str(out),
            "--frames",
            "2",
            "--map-error",
            "lod2",
        ],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    spec = yaml.safe_load((out / "scenario.yaml").read_text())
    assert spec["map"] == "map.gml" and spec["map_crs"] == "EPSG:32632"
    cfg = load_simulation_config(out / "scenario.yaml")
    sc = build_scenario(cfg)
    assert sc.source.format == "citygml"
    # the world holds the LoD2 wall and roof polygons unchanged
    from hybridloc_cli.simulation.world import Facet

    facets = [p for p in sc.world.primitives if isinstance(p, Facet)]
    surf = {tuple(np.round(s.vertices[0], 6)) for b in sc.source.buildings for s in b.surfaces}
    assert facets and all(tuple(np.round(f.vertices[0], 6)) in surf for f in facets)
    # the published map.gml (read by the maps loader) is inside the lod2 bounds, building by building
    from hybridloc_cli.maps import load_map

    pub = {b.id: b for b in load_map(out / "map.gml").buildings}
    truth = {b.id: b for b in sc.source.buildings}
    assert set(pub) == set(truth)
    worst = max(
        max(
            facade_errors(truth[k].footprint, pub[k].footprint, sc.published.errors[k])["pos_m"] for k in pub
        ),
        0.0,
    )
    assert 0.3 < worst <= 0.9 + 1e-4  # coordinates are written with 0.1 mm


@pytest.mark.realdata
def test_osm_drive_follows_the_highways(real_data, tmp_path):
    osm = real_data / "osm_kaiserslautern" / "kaiserslautern_uni.osm.gz"
    cfg = load_simulation_config(None, {"map_path": str(osm), "frames": 30, "map_error.model": "osm"})
    sc = build_scenario(cfg)
    import shapely

    streets = shapely.union_all([shapely.LineString(s) for s in sc.source.streets])
    d = shapely.distance(streets, shapely.points(sc.T_w_imu[:, :2, 3]))
    # the lane is offset from the centre line; corners are rounded with the turn radius
    assert d.max() < cfg.trajectory.lane_offset_m + cfg.trajectory.turn_radius_m
    assert np.median(d) == pytest.approx(cfg.trajectory.lane_offset_m, abs=0.5)
    lens = np.linalg.norm(np.diff(sc.T_w_imu[:, :2, 3], axis=0), axis=1) * 10.0
    assert lens.max() <= cfg.trajectory.speed_range_mps[1] + 1e-6
