"""``hybridloc show``: a frame's points over the map as a PNG, for a scenario and a plain KITTI raw drive."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from hybridloc_cli.cli.main import cli, main
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.simulation import simulate


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    cfg = SimulationConfig.model_validate(
        {"frames": 2, "city": {"blocks_x": 2, "blocks_y": 2}, "map_error": {"model": "osm"}}
    )
    return simulate(cfg, tmp_path_factory.mktemp("show") / "sc")


def _colours(path) -> int:
    img = np.asarray(Image.open(path).convert("RGB"))
    return len(np.unique(img.reshape(-1, 3), axis=0))


def test_show_scenario_frame(scenario, tmp_path):
    out = tmp_path / "f1.png"
    res = CliRunner().invoke(
        cli,
        ["show", str(scenario), "--frame", "1", "--out", str(out), "--radius", "40"],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    img = Image.open(out)
    assert img.format == "PNG" and img.size[0] > 600
    assert _colours(out) > 50  # map, points coloured by height, pose, prior box


def test_show_plain_kitti_drive_with_a_map(scenario, tmp_path):
    drive = scenario / "2011_09_26" / "2011_09_26_drive_0001_sync"
    out = tmp_path / "k.png"
    res = CliRunner().invoke(
        cli,
        ["show", str(drive), "--frame", "0", "--out", str(out), "--map", str(scenario / "map.osm")],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    assert _colours(out) > 50


def test_show_errors_name_the_frame_and_the_file(scenario, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["show", str(scenario), "--frame", "7", "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert err.startswith("Error:") and "frame 7" in err and "2 frames" in err
    res = CliRunner().invoke(cli, ["show", str(scenario), "--out", str(tmp_path / "x.jpg")])
    assert res.exit_code == 2 and "--out" in res.output
