"""eval on a real run: KITTI odometry sequence 00 (real scans and truth) through `hybridloc run`."""

from __future__ import annotations

from pathlib import Path

import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.evaluation.metrics import evaluate
from hybridloc_cli.evaluation.report import write_report

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "kitti_odometry_00.yaml"


@pytest.mark.realdata
@pytest.mark.slow  # runs the pipeline: a few seconds on a busy machine
def test_prior_sets_of_a_real_kitti_run_contain_the_truth(real_data, tmp_path):
    """The prior method's sets are Φ_init × [θ_init] with the bounded GNSS error (±5 m, ±10°): eval must find
    every real ground-truth pose inside them, radii 5 m and 10°, and report it."""
    gml = real_data / "citygml_karlsruhe_g3m" / "innenstadt_ost_4326_lod2.gml"  # any map: prior ignores it
    out = tmp_path / "run"
    # main() returns on success and exits 1 with "Error: …" on failure
    main(
        [
            "-q",
            "run",
            str(CONFIG),
            "--map",
            str(gml),
            "--methods",
            "prior",
            "--frames",
            "0:10",
            "--out",
            str(out),
        ]
    )
    met = evaluate(out)
    m = met.methods["prior"]
    assert m.frames == 10 and m.frames_ok == 10 and m.has_ground_truth
    assert m.containment_pct == 100.0
    assert m.avg_small_side_radius_m == pytest.approx(5.0, abs=0.01)  # the box in UTM, ±5 m
    assert m.avg_orientation_radius_deg == pytest.approx(10.0, abs=1e-6)
    assert 0 < m.max_translation_error_m <= 5.0 * 2**0.5 and m.max_orientation_error_deg <= 10.0
    files = write_report(met, plots=False)
    assert "| Encloses ground truth pose | 100.0 % |" in files.report_md.read_text()


@pytest.mark.realdata
def test_trajectory_plot_loads_the_runs_real_map(real_data, tmp_path, caplog):
    """run.json's map (real CityGML of Karlsruhe) is loaded with the run's config and drawn."""
    import json

    import numpy as np
    from test_eval_support import synthetic_run

    from hybridloc_cli.evaluation.plots import load_plot_map, plot_trajectory

    gml = real_data / "citygml_karlsruhe_g3m" / "innenstadt_ost_4326_lod2.gml"
    root = synthetic_run(tmp_path / "run", np.random.default_rng(0), n=20)
    meta = json.loads((root / "run.json").read_text())
    (root / "run.json").write_text(json.dumps({**meta, "map": str(gml)}))
    met = evaluate(root)
    bmap = load_plot_map(met.run)
    assert bmap is not None and bmap.crs == "EPSG:32632" and len(bmap.buildings) == 345
    plot_trajectory(met, tmp_path / "t.png", bmap)
    assert "could not be loaded" not in caplog.text
