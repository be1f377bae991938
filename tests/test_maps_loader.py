"""Format detection, bad input and ``hybridloc map info`` (library and CLI)."""

from __future__ import annotations

import bz2
import gzip
import json
import time

import numpy as np
import pytest
from click.testing import CliRunner
from test_maps_citygml import CORNERS, building_xml, city_model
from test_maps_osm import osm_xml, small_city

from hybridloc_cli.cli.main import cli, main
from hybridloc_cli.config.core import MapConfig
from hybridloc_cli.errors import MapFormatError
from hybridloc_cli.maps import READERS, detect_format, load_map, map_summary


@pytest.fixture()
def osm_file(tmp_path):
    p = tmp_path / "city.osm"
    p.write_text(small_city())
    return p


@pytest.fixture()
def gml_file(tmp_path):
    p = tmp_path / "b.gml"
    p.write_text(city_model("2.0", [building_xml("2.0", "B1", CORNERS)], "EPSG:25832"))
    return p


def test_registry_is_explicit():
    assert set(READERS) == {"osm", "osm-pbf", "citygml"}


def test_detection_ignores_the_file_name(tmp_path, osm_file, gml_file):
    cases = {
        "a.gml": (gzip.compress(osm_file.read_bytes()), ("osm", "gzip")),
        "b.osm": (bz2.compress(gml_file.read_bytes()), ("citygml", "bz2")),
        "c.txt": (osm_file.read_bytes(), ("osm", None)),
        "d": (b"\xef\xbb\xbf" + gml_file.read_bytes(), ("citygml", None)),  # byte-order mark
        "e": (osm_file.read_bytes().replace(b"?>", b"?>\n<!-- exported -->\n", 1), ("osm", None)),
    }
    for name, (blob, want) in cases.items():
        p = tmp_path / name
        p.write_bytes(blob)
        assert detect_format(p) == want, name
    assert load_map(tmp_path / "b.osm").format == "citygml-2.0"


@pytest.mark.parametrize(("content", "pattern"), [
    (b'<?xml version="1.0"?>\n<svg xmlns="http://www.w3.org/2000/svg"></svg>',
     r"XML root <svg>; expected OSM XML"),
    (b"\x89PNG\r\n\x1a\n" + bytes(100), r"neither XML nor OSM PBF; expected .*CityGML"),
    (b"", r"neither XML nor OSM PBF"),
    (gzip.compress(b"hello world", mtime=0), r"gzip-compressed data is neither XML nor OSM PBF"),
])
def test_unknown_formats_say_what_was_looked_for(tmp_path, content, pattern):
    p = tmp_path / "thing.osm"
    p.write_bytes(content)
    with pytest.raises(MapFormatError, match=pattern) as err:
        load_map(p)
    assert str(p) in str(err.value) and "\n" not in str(err.value)


def test_truncated_gzip(tmp_path, osm_file):
    blob = gzip.compress(osm_file.read_bytes() * 20)
    p = tmp_path / "cut.osm.gz"
    p.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(MapFormatError, match=r"cut\.osm\.gz"):
        load_map(p)


def test_missing_file(tmp_path):
    with pytest.raises(MapFormatError, match="no such map file"):
        load_map(tmp_path / "nope.osm")


def test_malformed_xml_far_into_a_large_file(tmp_path):
    # past the part read for detection: the error comes from the full parse and still names the line
    nodes = {i: (float(i % 100), float(i // 100)) for i in range(1, 3001)}
    text = osm_xml(nodes, [(1, [1, 2, 102, 101, 1], {"building": "yes"})])
    lines = text.splitlines()
    k = len(lines) - 3
    lines[k] = lines[k].replace("<tag", "<tag <", 1)
    p = tmp_path / "big.osm"
    p.write_text("\n".join(lines))
    with pytest.raises(MapFormatError, match=rf"big\.osm: malformed XML .*line {k + 1}\b"):
        load_map(p)


def test_facade_bounds_come_from_the_config(osm_file):
    m = load_map(osm_file, config=MapConfig(pos_bound_m=0.5, angle_bound_deg=2.0))
    assert m.facades.pos_bound_m == 0.5
    assert m.facades.angle_bound_rad == pytest.approx(np.deg2rad(2.0))


def test_map_crs_from_config(tmp_path):
    p = tmp_path / "nocrs.gml"
    p.write_text(city_model("1.0", [building_xml("1.0", "B1", CORNERS)]))
    assert load_map(p, config=MapConfig(crs="EPSG:25832")).source_crs == "EPSG:25832"


def test_summary_keys(osm_file):
    s = map_summary(load_map(osm_file))
    assert {"format", "crs", "buildings", "facades", "bounds"} <= set(s)
    assert s["buildings"] == 4 and s["facades"] == 18 and s["crs"] == "EPSG:32632"
    assert s["streets"] == 1 and s["warnings"] == 3
    e0, n0, e1, n1 = s["bounds"]
    assert e1 - e0 == pytest.approx(80.0, abs=0.01) and n1 - n0 == pytest.approx(70.0, abs=0.01)
    json.dumps(s)


# ------------------------------------------------------------------------------------------------- CLI
def test_cli_map_info_json(osm_file):
    res = CliRunner().invoke(cli, ["map", "info", str(osm_file), "--format", "json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["format"] == "osm" and out["buildings"] == 4 and out["facades"] == 18
    assert len(out["bounds"]) == 4 and out["crs"] == "EPSG:32632"


def test_cli_map_info_text(gml_file):
    res = CliRunner().invoke(cli, ["map", "info", str(gml_file)])
    assert res.exit_code == 0, res.output
    assert "citygml-2.0" in res.stdout and "EPSG:32632" in res.stdout and "facades    4" in res.stdout


def test_cli_map_crs_option(tmp_path):
    p = tmp_path / "nocrs.gml"
    p.write_text(city_model("1.0", [building_xml("1.0", "B1", CORNERS)]))
    res = CliRunner().invoke(cli, ["map", "info", str(p), "--map-crs", "EPSG:25832", "--format", "json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["source_crs"] == "EPSG:25832"


def test_cli_errors_are_one_line_exit_1(tmp_path, capsys):
    p = tmp_path / "nocrs.gml"
    p.write_text(city_model("1.0", [building_xml("1.0", "B1", CORNERS)]))
    with pytest.raises(SystemExit) as exc:
        main(["map", "info", str(p)])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("Error: ") and "--map-crs" in err[0] and "nocrs.gml" in err[0]

    bad = tmp_path / "bad.osm"
    bad.write_text('<?xml version="1.0"?>\n<osm>\n<node id="1" lat="1" lon="2">\n</osm>\n')
    with pytest.raises(SystemExit) as exc:
        main(["map", "info", str(bad)])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.osm: malformed XML at line 4" in err[0]


def test_cli_error_without_standalone_mode(tmp_path):
    p = tmp_path / "x.osm"
    p.write_bytes(b"junk")
    with pytest.raises(MapFormatError, match="unknown map format"):
        cli.main(["map", "info", str(p)], standalone_mode=False)


# ------------------------------------------------------------------------------------------- real data
REAL_MAPS = [
    ("osm_osmnx_testdata/planet_10.068,48.135_10.071,48.137.osm", None, "osm"),
    ("osm_osmnx_testdata/West-Oakland.osm.bz2", None, "osm"),
    ("osm_osmnx_testdata/West-Oakland_2017-10-10.osm.bz2", None, "osm"),
    ("osm_osmnx_testdata/aguascalientes.osm.bz2", None, "osm"),
    ("osm_osmnx_testdata/aguascalientes.osm.pbf", None, "osm-pbf"),
    ("osm_kaiserslautern/kaiserslautern_cc.osm.gz", None, "osm"),
    ("osm_kaiserslautern/kaiserslautern_uni.osm.gz", None, "osm"),
    ("citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml", "EPSG:31467", "citygml-1.0"),
    ("citygml_karlsruhe_g3m/innenstadt_ost_4326_lod2.gml", None, "citygml-2.0"),
]


@pytest.mark.realdata
@pytest.mark.parametrize(("name", "crs", "fmt"), REAL_MAPS)
def test_cli_on_every_real_map(real_data, name, crs, fmt):
    args = ["map", "info", str(real_data / name), "--format", "json"] + (["--map-crs", crs] if crs else [])
    t = time.perf_counter()
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["format"] == fmt and out["crs"].startswith("EPSG:32") and out["facades"] > out["buildings"] > 0
    assert time.perf_counter() - t < 30
