"""OSM readers: osmnx (XML) and pyosmium (PBF, and XML as a cross-check) on hand-made and real files."""

from __future__ import annotations

import bz2
import gzip
import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import osmium
import pytest
import shapely
from shapely.geometry import Point, Polygon

from hybridloc_cli.config.core import MapConfig
from hybridloc_cli.errors import MapFormatError
from hybridloc_cli.maps import load_map
from hybridloc_cli.maps.osm import parse_length_m, read_osm_xml, read_osm_xml_pyosmium
from hybridloc_cli.maps.projection import to_map, to_wgs84

LAT0, LON0 = 49.0, 8.4  # Karlsruhe


def lonlat(x, y):
    """UTM 32N grid metres east / north of (LAT0, LON0) → (lon, lat)."""
    e0, n0 = to_map("EPSG:32632", LAT0, LON0)
    lat, lon = to_wgs84("EPSG:32632", e0 + x, n0 + y)
    return float(lon), float(lat)


def osm_xml(nodes: dict[int, tuple[float, float]], ways: list[tuple[int, list[int], dict]],
            relations: list[tuple[int, list[tuple[str, int, str]], dict]] = ()) -> str:
    """An OSM XML document; node positions in local metres."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="hybridloc tests">']
    for nid, (x, y) in sorted(nodes.items()):
        lon, lat = lonlat(x, y)
        out.append(f'  <node id="{nid}" lat="{lat:.9f}" lon="{lon:.9f}"/>')
    for wid, refs, tags in sorted(ways, key=lambda w: w[0]):  # OSM files are sorted by type and id
        out.append(f'  <way id="{wid}">')
        out += [f'    <nd ref="{r}"/>' for r in refs]
        out += [f'    <tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        out.append("  </way>")
    for rid, members, tags in sorted(relations, key=lambda r: r[0]):
        out.append(f'  <relation id="{rid}">')
        out += [f'    <member type="{t}" ref="{r}" role="{role}"/>' for t, r, role in members]
        out += [f'    <tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        out.append("  </relation>")
    out.append("</osm>")
    return "\n".join(out) + "\n"


def small_city() -> str:
    """Two touching houses, a courtyard block (multipolygon), broken buildings, a street and a footpath."""
    nodes = {
        # house A 20 × 10 and house B 10 × 10 sharing the wall x = 20 (nodes 2, 3)
        1: (0, 0), 2: (20, 0), 3: (20, 10), 4: (0, 10), 5: (30, 0), 6: (30, 10),
        # courtyard block 30 × 30 with a 10 × 10 courtyard
        11: (0, 40), 12: (30, 40), 13: (30, 70), 14: (0, 70),
        21: (10, 50), 22: (20, 50), 23: (20, 60), 24: (10, 60),
        # an unclosed building (cut at the extract edge), a building=no shed, a bad height
        31: (50, 0), 32: (60, 0), 33: (60, 10),
        41: (50, 40), 42: (55, 40), 43: (55, 45), 44: (50, 45),
        51: (70, 40), 52: (80, 40), 53: (80, 50), 54: (70, 50),
        # a street and a footway
        61: (-10, -20), 62: (40, -20), 63: (90, -15), 64: (0, 30), 65: (40, 30),
    }
    ways = [
        (101, [1, 2, 3, 4, 1], {"building": "yes", "height": "12 m"}),
        (102, [2, 5, 6, 3, 2], {"building": "house", "building:levels": "3"}),
        (111, [11, 12, 13, 14, 11], {}),
        (112, [21, 22, 23, 24, 21], {}),
        (103, [31, 32, 33], {"building": "yes"}),
        (104, [41, 42, 43, 99999, 41], {"building": "yes"}),  # node 99999 is not in the file
        (105, [41, 42, 43, 44, 41], {"building": "no"}),
        (106, [51, 52, 53, 54, 51], {"building": "yes", "height": "tall"}),
        (201, [61, 62, 63], {"highway": "residential", "name": "Hauptstraße"}),
        (202, [64, 65], {"highway": "footway"}),
    ]
    relations = [
        (301, [("way", 111, "outer"), ("way", 112, "inner")],
         {"type": "multipolygon", "building": "apartments", "height": "20"}),
    ]
    return osm_xml(nodes, ways, relations)


@pytest.fixture()
def city_file(tmp_path) -> Path:
    p = tmp_path / "city.osm"
    p.write_text(small_city(), encoding="utf-8")
    return p


def test_parse_length():
    assert parse_length_m("12") == 12.0
    assert parse_length_m("12.5 m") == 12.5
    assert parse_length_m("12,5") == 12.5
    assert parse_length_m("40 ft") == pytest.approx(12.192)
    assert parse_length_m("40'") == pytest.approx(12.192)
    assert parse_length_m("12'6\"") == pytest.approx(12.5 * 0.3048)
    assert parse_length_m("tall") is None
    assert parse_length_m("12;15") is None
    assert parse_length_m(None) is None


def test_small_city_buildings_heights_holes_streets(city_file, caplog):
    with caplog.at_level(logging.WARNING):
        m = load_map(city_file, config=MapConfig(level_height_m=3.0, default_height_m=7.0))
    assert m.format == "osm" and m.crs == "EPSG:32632" and m.source_crs == "EPSG:4326"
    ids = [b.id for b in m.buildings]
    assert ids == ["way/101", "way/102", "way/106", "relation/301"]
    heights = {b.id: b.height_m for b in m.buildings}
    assert heights == {"way/101": 12.0, "way/102": 9.0, "way/106": 7.0, "relation/301": 20.0}
    # skipped elements are named in WARNINGs and kept in BuildingMap.warnings
    for wid in ("way 103", "way 104"):
        assert any(w.startswith(wid) for w in m.warnings)
        assert wid in caplog.text
    assert any("way/106" in w and "tall" in w for w in m.warnings)
    assert len(m.warnings) == 3
    # the courtyard is a hole; its area and position survive the projection
    block = m.buildings[3].footprint
    assert len(block.interiors) == 1
    assert block.area == pytest.approx(900 - 100, rel=1e-3)
    e0, n0 = to_map(m.crs, LAT0, LON0)
    assert block.contains(Point(e0 + 5, n0 + 45)) and not block.contains(Point(e0 + 15, n0 + 55))
    # only the drivable street, as a polyline in the map frame
    assert len(m.streets) == 1 and m.streets[0].shape == (3, 2)
    assert np.allclose(m.streets[0][0], [e0 - 10, n0 - 20], atol=0.01)


def test_small_city_facades(city_file):
    m = load_map(city_file)
    f = m.facades
    # houses A (4 walls) and B (4 walls) lose their shared wall; the block has 4 + 4 courtyard walls;
    # building 106 has 4
    assert np.bincount(f.building).tolist() == [3, 3, 4, 8]
    assert f.pos_bound_m == 1.8 and f.angle_bound_rad == pytest.approx(np.deg2rad(4.5))
    for k, b in enumerate(m.buildings):
        sel = f.building == k
        mid = (f.a1[sel] + f.a2[sel]) / 2
        assert not any(b.footprint.contains(Point(p)) for p in mid + 0.05 * f.normal[sel])


def test_compression_is_detected_from_the_contents(city_file, tmp_path):
    ref = load_map(city_file)
    data = city_file.read_bytes()
    variants = {
        "city.osm.gz": gzip.compress(data), "city.osm.bz2": bz2.compress(data),
        "misnamed_gzip.osm": gzip.compress(data), "misnamed_bz2.xml": bz2.compress(data),
    }
    for name, blob in variants.items():
        p = tmp_path / name
        p.write_bytes(blob)
        m = load_map(p)
        assert [b.id for b in m.buildings] == [b.id for b in ref.buildings], name
        assert np.allclose(m.facades.a1, ref.facades.a1), name


def test_pbf_reader_gives_the_same_map(city_file, tmp_path):
    pbf = tmp_path / "city.osm.pbf"
    with osmium.SimpleWriter(str(pbf)) as w:
        for obj in osmium.FileProcessor(str(city_file)):
            w.add(obj)
    a, b = load_map(city_file), load_map(pbf)
    assert b.format == "osm-pbf"
    assert [x.id for x in a.buildings] == [x.id for x in b.buildings]
    assert [x.height_m for x in a.buildings] == [x.height_m for x in b.buildings]
    for x, y in zip(a.buildings, b.buildings, strict=True):
        assert x.footprint.hausdorff_distance(y.footprint) < 0.02  # PBF stores 1e-7° (≈ 1 cm)
    assert len(a.facades) == len(b.facades)
    assert sorted(a.warnings) == sorted(b.warnings)


def test_relation_with_missing_member_is_skipped_with_a_warning(tmp_path):
    nodes = {1: (0, 0), 2: (10, 0), 3: (10, 10), 4: (0, 10)}
    xml = osm_xml(nodes, [(1, [1, 2, 3, 4, 1], {"building": "yes"}), (2, [1, 2, 77], {})],
                  [(5, [("way", 404, "outer")], {"type": "multipolygon", "building": "yes"}),
                   # osmnx 2.1 crashes on a relation whose member way has missing nodes; we must not
                   (6, [("way", 2, "outer")], {"type": "multipolygon", "landuse": "grass"})])
    p = tmp_path / "m.osm"
    p.write_text(xml)
    m = load_map(p)
    assert [b.id for b in m.buildings] == ["way/1"]
    assert any(w.startswith("relation 5 ") and "404" in w for w in m.warnings)


def test_no_buildings_is_an_error(tmp_path):
    p = tmp_path / "roads.osm"
    p.write_text(osm_xml({1: (0, 0), 2: (50, 0)}, [(1, [1, 2], {"highway": "residential"})]))
    with pytest.raises(MapFormatError, match=r"roads\.osm: no buildings"):
        load_map(p)


def test_malformed_osm_names_file_and_line(tmp_path):
    text = small_city().replace('<way id="103">', '<way id="103"', 1)
    p = tmp_path / "broken.osm"
    p.write_text(text)
    line = next(i for i, s in enumerate(text.splitlines(), 1) if '<way id="103"' in s)
    with pytest.raises(MapFormatError) as err:
        load_map(p)
    msg = str(err.value)
    assert "broken.osm" in msg and "malformed XML" in msg
    assert f"line {line}" in msg or f"line {line + 1}" in msg  # the parser notices on the next line
    assert "\n" not in msg


def test_southern_hemisphere_zone(tmp_path):
    xml = small_city().replace('lat="49.', 'lat="-33.')
    p = tmp_path / "south.osm"
    p.write_text(xml)
    assert load_map(p).crs == "EPSG:32732"


# ------------------------------------------------------------------------------------------- real data
def count_buildings(path: Path) -> tuple[int, set[str]]:
    """Independent count with xml.etree: building ways and multipolygon relations that can be footprints,
    and the ids of the ones that cannot (unclosed, < 4 nodes, missing nodes or member ways)."""
    with open(path, "rb") as f:
        head = f.read(3)
    opener = gzip.open if head[:2] == b"\x1f\x8b" else bz2.open if head == b"BZh" else open
    with opener(path, "rb") as f:
        root = ET.parse(f).getroot()
    nodes = {n.get("id") for n in root.iter("node")}
    ways = {w.get("id"): [nd.get("ref") for nd in w.iter("nd")] for w in root.iter("way")}

    def tags(el):
        return {t.get("k"): t.get("v") for t in el.iter("tag")}

    ok, bad = 0, set()
    for w in root.iter("way"):
        if tags(w).get("building") in (None, "no"):
            continue
        refs = ways[w.get("id")]
        if len(refs) < 4 or refs[0] != refs[-1] or not nodes.issuperset(refs):
            bad.add(f"way {w.get('id')}")
        else:
            ok += 1
    for r in root.iter("relation"):
        t = tags(r)
        if t.get("building") in (None, "no") or t.get("type") != "multipolygon":
            continue
        members = [m.get("ref") for m in r.iter("member") if m.get("type") == "way"]
        if not members or any(m not in ways or not nodes.issuperset(ways[m]) for m in members):
            bad.add(f"relation {r.get('id')}")
        else:
            ok += 1
    return ok, bad


OSM_FILES = [
    "osm_osmnx_testdata/planet_10.068,48.135_10.071,48.137.osm",
    "osm_osmnx_testdata/West-Oakland.osm.bz2",
    "osm_osmnx_testdata/West-Oakland_2017-10-10.osm.bz2",
    "osm_osmnx_testdata/aguascalientes.osm.bz2",
    "osm_kaiserslautern/kaiserslautern_cc.osm.gz",
    "osm_kaiserslautern/kaiserslautern_uni.osm.gz",
    pytest.param("osm_kaiserslautern/kaiserslautern.osm.gz", marks=pytest.mark.slow),
]


@pytest.mark.realdata
@pytest.mark.parametrize("name", OSM_FILES)
def test_real_osm_building_count_matches_the_xml(real_data, name):
    path = real_data / name
    expected, skipped = count_buildings(path)
    m = load_map(path)
    assert len(m.buildings) == expected
    warned = {" ".join(w.split()[:2]) for w in m.warnings}
    assert skipped <= warned, sorted(skipped - warned)[:5]
    assert len(m.facades) > 2 * len(m.buildings)
    assert m.crs.startswith("EPSG:32")
    assert len(m.streets) > 0


@pytest.mark.realdata
def test_real_aguascalientes_bz2_and_pbf_are_the_same_map(real_data):
    a = load_map(real_data / "osm_osmnx_testdata/aguascalientes.osm.bz2")
    b = load_map(real_data / "osm_osmnx_testdata/aguascalientes.osm.pbf")
    assert (a.format, b.format) == ("osm", "osm-pbf")
    assert len(a.buildings) == 35
    assert [x.id for x in a.buildings] == [x.id for x in b.buildings]
    assert [x.height_m for x in a.buildings] == [x.height_m for x in b.buildings]
    for x, y in zip(a.buildings, b.buildings, strict=True):
        assert x.footprint.symmetric_difference(y.footprint).area < 1e-6
    fa = np.sort(np.round(np.c_[a.facades.a1, a.facades.a2], 4), axis=0)
    fb = np.sort(np.round(np.c_[b.facades.a1, b.facades.a2], 4), axis=0)
    assert np.array_equal(fa, fb)  # ring start vertices may differ between the two readers
    assert len(a.streets) == len(b.streets)


@pytest.mark.realdata
def test_real_osmnx_and_pyosmium_readers_agree(real_data):
    path = real_data / "osm_kaiserslautern/kaiserslautern_cc.osm.gz"
    a = read_osm_xml(path, "gzip", crs=None, config=MapConfig())
    b = read_osm_xml_pyosmium(path, "gzip", crs=None, config=MapConfig())
    assert a.ids == b.ids and len(a.ids) == 1893
    assert np.allclose(a.heights_m, b.heights_m)
    diff = shapely.area(shapely.symmetric_difference(np.array(a.footprints), np.array(b.footprints)))
    assert diff.max() < 1e-14  # square degrees: identical up to rounding
    assert sorted(a.warnings) == sorted(b.warnings)


@pytest.mark.realdata
def test_real_kaiserslautern_cc_footprints_are_right(real_data):
    m = load_map(real_data / "osm_kaiserslautern/kaiserslautern_cc.osm.gz")
    # PROVENANCE: lat 49.43608–49.44599, lon 7.76012–7.77693, UTM 32N
    lat, lon = to_wgs84(m.crs, np.array(m.bounds[0::2]), np.array(m.bounds[1::2]))
    assert m.crs == "EPSG:32632"
    assert 49.430 < lat.min() and lat.max() < 49.452 and 7.755 < lon.min() and lon.max() < 7.782
    areas = np.array([b.footprint.area for b in m.buildings])
    assert 20 < np.median(areas) < 400  # m², a city centre
    assert all(isinstance(b.footprint, Polygon | shapely.MultiPolygon) for b in m.buildings)


def test_a_building_way_cut_by_the_extract_boundary_is_said_plainly():
    from hybridloc_cli.maps.osm import way_problem

    assert way_problem(5, True, 5) == "none of its 5 nodes is in the file (cut by the extract boundary)"
    assert way_problem(5, True, 2) == "2 of its 5 nodes are not in the file (cut by the extract boundary)"
    assert way_problem(5, True, 0) is None
