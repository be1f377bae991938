"""Configuration defaults a dataset declares (``DatasetInfo.extra["config_defaults"]``): applied under the
user's configuration by ``runner.prepare`` and written out resolved; a value the user set wins."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import RunConfig, load_config, read_yaml
from hybridloc_cli.datasets import detect
from hybridloc_cli.datasets.carmen import REFERENCE_RUN_DEFAULTS, WEAN_RUN_DEFAULTS
from hybridloc_cli.datasets.indoor import INDOOR_RUN_DEFAULTS
from hybridloc_cli.errors import ConfigError, DatasetError
from hybridloc_cli.evaluation.runner import prepare
from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scen(tmp_path_factory):
    out = tmp_path_factory.mktemp("defaults") / "scen"
    simulate_indoor(
        out,
        IndoorSimConfig(seed=1, locations=("A",), repeats=1, trip_plus_m=0.3, trip_minus_m=0.3, rate_hz=2.0),
    )
    return out


def test_packaged_indoor_defaults_are_indoor_all_yaml():
    """The loader's defaults are the paper's setting of configs/indoor_all.yaml (one source of truth each for
    users of the file and of `hybridloc run DIR`: they must not drift apart)."""
    data = read_yaml(REPO / "configs" / "indoor_all.yaml")
    assert data["ekf"] == INDOOR_RUN_DEFAULTS["ekf"]
    assert set(INDOOR_RUN_DEFAULTS) == {"ekf"}


def test_indoor_defaults_applied_without_a_config(scen, tmp_path):
    defaults = detect(scen).extra["config_defaults"]
    assert {k: v for k, v in defaults.items() if k != "odometry"} == INDOOR_RUN_DEFAULTS
    # and the odometry bounds the scenario declares (for hybrid-track; docs/indoor.md "Interval tracking on ubot-lab")
    declared = yaml.safe_load((scen / "scenario.yaml").read_text())["odometry_bounds"]
    assert defaults["odometry"] == {k: v for k, v in declared.items() if k != "basis"}
    cfg = prepare(scen, RunConfig(), methods=["ekf"]).config
    assert cfg.ekf.disagreement_threshold_m == 0.2 and cfg.ekf.max_range_m == 8.0
    assert cfg.ekf.motion.alpha1 == 0.01 and cfg.ekf.indoor.qr_yaw_sigma_deg == 1.0
    # what the dataset does not name keeps the general defaults
    assert cfg.ekf.iterations == 5 and cfg.ekf.indoor.qr_heading == "plane" and cfg.amcl.max_particles == 10000
    # map bounds still come from the scenario (the defaults do not touch the map section)
    assert cfg.map.pos_bound_m == 0.05 and cfg.map.angle_bound_deg == 1.0
    # `hybridloc run DIR` writes the resolved values
    out = tmp_path / "res"
    main(["-q", "run", str(scen), "--methods", "ekf", "--frames", "0:3", "--out", str(out)])
    written = yaml.safe_load((out / "config.yaml").read_text())
    assert written["ekf"]["disagreement_threshold_m"] == 0.2 and written["ekf"]["azimuth_bins"] == 360
    assert written["ekf"]["iterations"] == 5


def test_explicit_user_values_win(scen, tmp_path):
    conf = tmp_path / "mine.yaml"
    conf.write_text("ekf:\n  disagreement_threshold_m: 0.5\n  motion: {alpha1: 0.03}\n  indoor: {use_camera: false}\n")
    cfg = prepare(scen, load_config(conf), methods=["ekf"]).config
    assert cfg.ekf.disagreement_threshold_m == 0.5 and cfg.ekf.indoor.use_camera is False
    assert cfg.ekf.motion.alpha1 == 0.03
    # the dataset's values fill in what the user's section leaves out
    assert cfg.ekf.max_range_m == 8.0 and cfg.ekf.motion.alpha3 == 0.001 and cfg.ekf.indoor.qr_yaw_sigma_deg == 1.0
    # a user value equal to the general default is still the user's
    conf.write_text("ekf:\n  max_range_m: 40.0\n")
    assert prepare(scen, load_config(conf), methods=["ekf"]).config.ekf.max_range_m == 40.0


def test_scenario_run_defaults_replace_the_packaged_ones(scen, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(scen, d)
    meta = yaml.safe_load((d / "scenario.yaml").read_text())
    meta["run_defaults"] = {"ekf": {"iterations": 2}, "amcl": {"likelihood": {"beams": 90}}}
    (d / "scenario.yaml").write_text(yaml.safe_dump(meta))
    cfg = prepare(d, RunConfig(), methods=["ekf"]).config
    assert cfg.ekf.iterations == 2 and cfg.ekf.disagreement_threshold_m == 2.0
    # a partial nested section keeps the method's own defaults (AMCL's σ_hit 0.2, not the generic 0.5)
    assert cfg.amcl.likelihood.beams == 90 and cfg.amcl.likelihood.sigma_hit_m == 0.2
    meta["run_defaults"] = {"ekf": {"no_such_option": 1}}
    (d / "scenario.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(ConfigError, match=r"config defaults of the dataset: field 'ekf.no_such_option'"):
        prepare(d, RunConfig(), methods=["ekf"])
    meta["run_defaults"] = [1, 2]
    (d / "scenario.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(DatasetError, match="'run_defaults' must be a mapping"):
        detect(d)


def test_wean_logs_declare_their_amcl_defaults(real_data, tmp_path):
    d = real_data / "cmu_wean_hall_mcl"
    assert detect(d / "robotdata1.log.gz").extra["config_defaults"] == WEAN_RUN_DEFAULTS
    cfg = prepare(d / "robotdata1.log.gz", RunConfig(), methods=["amcl"]).config
    assert cfg.amcl.max_particles == 20000 and cfg.amcl.motion.alpha3 == 0.05
    assert cfg.amcl.likelihood.max_range_m == 30.0 and cfg.amcl.likelihood.beams == 60
    assert cfg.iamcl.base.max_particles == 20000 and cfg.iamcl.base.update_min_d == 0.05
    conf = tmp_path / "c.yaml"
    conf.write_text("amcl:\n  max_particles: 5000\n")
    cfg = prepare(d / "robotdata1.log.gz", load_config(conf), methods=["amcl"]).config
    assert cfg.amcl.max_particles == 5000 and cfg.amcl.motion.alpha1 == 0.05
    # the logs with reference poses declare the AMCL laser model and exponent (docs/indoor.md), the user's wins
    intel = real_data / "radish_carmen_corrected_logs" / "intel-corrected.log.gz"
    assert detect(intel).extra["config_defaults"] == REFERENCE_RUN_DEFAULTS
    cfg = prepare(intel, RunConfig(), methods=["amcl"]).config
    # AMCL: nav2's beam model, exponent 0.1; IAMCL's base: the likelihood field, 0.25
    assert cfg.amcl.laser_model_type == "beam" and cfg.amcl.likelihood_exponent == 0.1
    assert cfg.iamcl.base.laser_model_type == "likelihood_field" and cfg.iamcl.base.likelihood_exponent == 0.25
    assert cfg.amcl.motion.alpha1 == 0.2 and cfg.dataset.odometry_noise == (0.05, 0.01, 0.05, 0.01)
    conf.write_text("amcl:\n  likelihood_exponent: 1.0\n")
    assert prepare(intel, load_config(conf), methods=["amcl"]).config.amcl.likelihood_exponent == 1.0
