"""Global localization with AMCL (no prior): the tempering exponent by hand, a simulated ubot-lab run with its
priors withheld, the real CMU Wean Hall logs (map + raw odometry, no truth, no prior)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import yaml

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import RunConfig, build_config
from hybridloc_cli.evaluation.runner import method_seed, prepare
from hybridloc_cli.methods import METHODS, MethodContext
from hybridloc_cli.methods.amcl import AMCLLocalizer, particle_spread, tempering_exponent
from hybridloc_cli.methods.particles import effective_sample_size, normalize_log_weights
from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor


def _ess(log_w, ll, beta):
    w = normalize_log_weights(log_w + beta * ll)
    return effective_sample_size(w) / len(w)


def test_tempering_exponent_meets_the_ess_target():
    # two particles, the second e^-L less likely: ESS(β)/N = (1 + q)² / (2 (1 + q²)), q = e^(−βL)
    L = 50.0
    log_w = np.log(np.full(2, 0.5))
    ll = np.array([0.0, -L])
    for target in (0.6, 0.75, 0.9):
        b = tempering_exponent(log_w, ll, target)
        # closed form: (1 + q)² = 2 t (1 + q²), i.e. (1 − 2t) q² + 2 q + (1 − 2t) = 0, the root q in (0, 1]
        t = target
        qs = np.roots([1 - 2 * t, 2, 1 - 2 * t])
        q = float(qs[(qs.real > 0) & (qs.real <= 1)].real[0])
        assert b == pytest.approx(-np.log(q) / L, abs=1e-6)
        assert _ess(log_w, ll, b) >= target - 1e-9 and _ess(log_w, ll, b + 1e-3) < target
    # a scan that leaves enough effective particles is applied in full
    rng = np.random.default_rng(0)
    mild = rng.normal(0.0, 0.01, 1000)
    assert tempering_exponent(np.log(np.full(1000, 1e-3)), mild, 0.3) == 1.0


# ---- simulated: ubot-lab, location C, priors withheld ---------------------------------------------------
@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    out = tmp_path_factory.mktemp("global") / "lab"
    simulate_indoor(
        out,
        IndoorSimConfig(seed=4, locations=("C",), repeats=1, trip_plus_m=0.4, trip_minus_m=0.4, rate_hz=2.0),
    )
    return out


def test_global_amcl_converges_to_the_truth_without_a_prior(lab):
    """With no prior the particles start uniform over the lab's free space and converge onto the truth.

    Bounds from the measurements (10 filter seeds on this run and on location A): the spread fell below 0.5 m
    at frame 3–4; afterwards the error was 3.5–4.2 cm median, ≤ 9.5 cm max, where AMCL started from the
    prior gets 3.9 cm median, 6 cm max on the same frames (the 5 cm grid and the RPLIDAR's motion skew).
    Asserted: converged by frame 10, then median < 6 cm and max < 15 cm (three grid cells) from 3 frames
    after convergence on, and KLD has shrunk the set from 10 000 to < 2 000."""
    inp = prepare(lab, RunConfig(), methods=["amcl"])
    ctx = MethodContext(**{**inp.context.__dict__, "provides": inp.context.provides - {"prior"}})
    assert AMCLLocalizer.applicable(ctx) and not METHODS["mcl"].applicable(ctx)
    loc = AMCLLocalizer(ctx, np.random.default_rng(0))
    frames = [replace(inp.dataset[i], prior=None) for i in inp.frames]
    est = [loc.process(f) for f in frames]
    assert est[0].extra["global_init"] and est[0].extra["spread_m"] > 1.0  # the first scan leaves many modes
    assert est[0].extra["beta"] < 1.0  # … because it was tempered
    conv = [e.extra["converged"] for e in est]
    c = conv.index(True)
    assert c <= 10 and all(conv[c:])
    err = np.array([np.hypot(e.x - f.truth.x, e.y - f.truth.y) for e, f in zip(est, frames, strict=True)])[c + 3 :]
    assert np.median(err) < 0.06 and err.max() < 0.15, err
    assert est[-1].extra["particles"] < 2000 and est[-1].extra["beta"] == 1.0


def test_global_init_option_ignores_the_prior_and_needs_a_grid(lab):
    inp = prepare(lab, build_config({"amcl": {"global_init": True}}), methods=["amcl"])
    f = inp.dataset[0]
    loc = AMCLLocalizer(inp.context, np.random.default_rng(0))
    loc._initialise(f)
    n = len(loc.particles)
    assert loc.global_init and n == 10000
    assert particle_spread(loc.particles, np.ones(n)) > 2.0  # over the lab, not in the 0.5 m prior disc
    grid = inp.context.occupancy
    r, c = grid.world_to_cell(loc.particles[:, :2] + loc.origin)
    assert grid.free[r, c].mean() > 0.99  # drawn in free cells (jitter within the cell)
    no_grid = MethodContext(**{**inp.context.__dict__, "occupancy": None})
    with pytest.raises(ValueError, match="needs an occupancy grid"):
        AMCLLocalizer(no_grid, np.random.default_rng(0))._initialise(f)


# ---- the real CMU Wean Hall logs --------------------------------------------------------------------------
def test_global_amcl_explains_the_wean_scans(real_data):
    """robotdata1, first 250 scans, defaults of the run (the Wean logs declare 20 000 particles, their
    odometry noise and a 30 m beam range). Measured over 8 filter seeds: converged at scans 65–117, then a mean
    per-beam log-likelihood of −0.20 to −0.21 at the estimate; one seed converged on a wrong stretch of
    corridor with −0.63; 2 000 poses drawn uniformly over the free space score −2.40 on average (99.9th
    percentile −0.28). Threshold −0.4: between the right and the wrong convergence, far above chance."""
    d = real_data / "cmu_wean_hall_mcl"
    inp = prepare(d / "robotdata1.log.gz", build_config({"map": {"path": str(d / "wean.dat.gz")}}), frames=(0, 250))
    assert inp.config.amcl.max_particles == 20000 and "prior" not in inp.context.provides
    loc = AMCLLocalizer(inp.context, method_seed(0, "amcl"))
    est = [loc.process(inp.dataset[i]) for i in inp.frames]
    conv = [e.extra["converged"] for e in est]
    c = conv.index(True)
    assert c <= 150 and all(conv[c:])
    ll = np.array([e.extra["beam_ll"] for e in est])
    assert ll[150:].mean() > -0.4, ll[150:].mean()
    assert est[-1].extra["confidence"] > 0.9  # one cluster holds the weight


def test_hybridloc_run_on_a_wean_log(real_data, tmp_path):
    """`hybridloc run LOG --map wean.dat.gz --methods amcl` end to end (a short stretch)."""
    d = real_data / "cmu_wean_hall_mcl"
    out = tmp_path / "res"
    main(
        [
            "-q",
            "run",
            str(d / "robotdata3.log.gz"),
            "--map",
            str(d / "wean.dat.gz"),
            "--methods",
            "amcl",
            "--frames",
            "0:200",
            "--out",
            str(out),
        ]
    )
    est = pd.read_csv(out / "amcl" / "estimates.csv")
    assert len(est) == 200 and (est.status == "ok").all() and est.global_init.all()
    assert est.converged.iloc[-1] and est.spread_m.iloc[0] > 5.0
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["amcl"]["max_particles"] == 20000 and cfg["amcl"]["likelihood"]["max_range_m"] == 30.0
    assert cfg["amcl"]["likelihood"]["sigma_hit_m"] == 0.2  # the rest of the section keeps AMCL's defaults
