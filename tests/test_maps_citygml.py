"""CityGML 1.0 / 2.0 / 3.0: footprint rules, BuildingParts, surfaces, srsName spellings, axis order."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import Polygon

from hybridloc_cli.errors import MapFormatError
from hybridloc_cli.maps import load_map
from hybridloc_cli.maps.citygml import parse_srs_name
from hybridloc_cli.maps.projection import to_wgs84, transform

NS = {
    "1.0": dict(core="http://www.opengis.net/citygml/1.0", bldg="http://www.opengis.net/citygml/building/1.0",
                gml="http://www.opengis.net/gml", con="http://www.opengis.net/citygml/building/1.0"),
    "2.0": dict(core="http://www.opengis.net/citygml/2.0", bldg="http://www.opengis.net/citygml/building/2.0",
                gml="http://www.opengis.net/gml", con="http://www.opengis.net/citygml/building/2.0"),
    "3.0": dict(core="http://www.opengis.net/citygml/3.0", bldg="http://www.opengis.net/citygml/building/3.0",
                gml="http://www.opengis.net/gml/3.2", con="http://www.opengis.net/citygml/construction/3.0"),
}
E0, N0 = 456_000.0, 5_427_000.0  # ETRS89 / UTM 32N (EPSG:25832), Karlsruhe


def rect(x, y, w, d, angle_deg=0.0) -> np.ndarray:
    """(4, 2) corners of a w × d rectangle at (x, y), rotated about its first corner."""
    p = Polygon([(x, y), (x + w, y), (x + w, y + d), (x, y + d)])
    return np.asarray(affinity.rotate(p, angle_deg, origin=(x, y)).exterior.coords)[:4]


def _pos(ring_xyz: np.ndarray, order: str) -> str:
    cols = [1, 0, 2] if order == "ne" else [0, 1, 2]
    closed = np.vstack([ring_xyz, ring_xyz[:1]])[:, cols]
    return " ".join(repr(float(v)) for v in closed.ravel())


def _polygon(ring_xyz, order) -> str:
    pos = _pos(ring_xyz, order)
    return (f'<gml:Polygon><gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{pos}'
            "</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon>")


def _multi(rings, order, srs_attr="") -> str:
    members = "".join(f"<gml:surfaceMember>{_polygon(r, order)}</gml:surfaceMember>" for r in rings)
    return f"<gml:MultiSurface{srs_attr}>{members}</gml:MultiSurface>"


def box_surfaces(corners: np.ndarray, z0: float, h: float) -> dict[str, list[np.ndarray]]:
    """Ground, wall and roof rings (K, 3) of a prism over ``corners``."""
    lo = np.c_[corners, np.full(len(corners), z0)]
    hi = np.c_[corners, np.full(len(corners), z0 + h)]
    walls = [np.array([lo[i], lo[(i + 1) % 4], hi[(i + 1) % 4], hi[i]]) for i in range(4)]
    return {"ground": [lo[::-1]], "wall": walls, "roof": [hi]}


def building_xml(v: str, bid: str, corners, z0=110.0, h=12.0, rule="ground", order="en", srs_attr="",
                 part_tag=None) -> str:
    """One Building (or BuildingPart) whose footprint is only available through ``rule``."""
    s = box_surfaces(np.asarray(corners, float), z0, h)
    boundary = "core:boundary" if v == "3.0" else "bldg:boundedBy"
    kinds = {"ground": "GroundSurface", "wall": "WallSurface", "roof": "RoofSurface"}
    body = []
    if rule in ("ground", "walls"):
        use = ("ground", "wall", "roof") if rule == "ground" else ("wall", "roof")
        for k in use:
            for ring in s[k]:
                tag = f"{'con' if v == '3.0' else 'bldg'}:{kinds[k]}"
                prop = "core:lod2MultiSurface" if v == "3.0" else "bldg:lod2MultiSurface"
                body.append(f"<{boundary}><{tag}><{prop}>{_multi([ring], order, srs_attr)}</{prop}></{tag}>"
                            f"</{boundary}>")
    elif rule == "lod0":  # flat: the height comes from the attribute
        if v == "3.0":
            body.append(f"<bldg:height><con:Height><con:value>{h}</con:value></con:Height></bldg:height>")
        else:
            body.append(f'<bldg:measuredHeight uom="m">{h}</bldg:measuredHeight>')
        prop = "core:lod0MultiSurface" if v == "3.0" else "bldg:lod0FootPrint"
        body.append(f"<{prop}>{_multi(s['ground'], order, srs_attr)}</{prop}>")
    elif rule == "solid":
        prop = "core:lod1Solid" if v == "3.0" else "bldg:lod1Solid"
        members = "".join(f"<gml:surfaceMember>{_polygon(r, order)}</gml:surfaceMember>"
                          for r in [*s["ground"], *s["wall"], *s["roof"]])
        body.append(f"<{prop}><gml:Solid{srs_attr}><gml:exterior><gml:CompositeSurface>{members}"
                    f"</gml:CompositeSurface></gml:exterior></gml:Solid></{prop}>")
    tag = part_tag or "bldg:Building"
    return f'<{tag} gml:id="{bid}">{"".join(body)}</{tag}>'


def city_model(v: str, members: list[str], srs_name: str | None = None, envelope=None) -> str:
    ns = NS[v]
    env = ""
    if srs_name is not None:
        lo, hi = envelope or ("0 0 0", "1 1 1")
        env = (f'<gml:boundedBy><gml:Envelope srsName="{srs_name}" srsDimension="3"><gml:lowerCorner>{lo}'
               f"</gml:lowerCorner><gml:upperCorner>{hi}</gml:upperCorner></gml:Envelope></gml:boundedBy>")
    body = "".join(f"<core:cityObjectMember>{m}</core:cityObjectMember>" for m in members)
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<core:CityModel xmlns:core="{ns["core"]}" '
            f'xmlns:bldg="{ns["bldg"]}" xmlns:con="{ns["con"]}" xmlns:gml="{ns["gml"]}">\n{env}\n{body}\n'
            "</core:CityModel>\n")


def expected_footprint(corners, src="EPSG:25832", dst="EPSG:32632") -> Polygon:
    c = np.asarray(corners, float)
    x, y = transform(src, dst, c[:, 0], c[:, 1])
    return Polygon(np.c_[x, y])


CORNERS = rect(E0, N0, 20.0, 12.0, angle_deg=17.0)


@pytest.mark.parametrize("version", ["1.0", "2.0", "3.0"])
@pytest.mark.parametrize("rule", ["ground", "lod0", "walls", "solid"])
def test_footprint_rules_in_every_version(tmp_path, version, rule):
    p = tmp_path / "b.gml"
    p.write_text(city_model(version, [building_xml(version, "B1", CORNERS, rule=rule)], "EPSG:25832"))
    m = load_map(p)
    assert m.format == f"citygml-{version}"
    assert m.crs == "EPSG:32632" and m.source_crs == "EPSG:25832"
    assert [b.id for b in m.buildings] == ["B1"]
    fp = m.buildings[0].footprint
    assert fp.hausdorff_distance(expected_footprint(CORNERS)) < 1e-6
    assert len(m.facades) == 4
    assert m.buildings[0].height_m == pytest.approx(12.0)
    assert m.buildings[0].ground_z_m == pytest.approx(110.0)


def test_lod2_surfaces_are_kept_in_the_map_frame(tmp_path):
    p = tmp_path / "b.gml"
    p.write_text(city_model("2.0", [building_xml("2.0", "B1", CORNERS, rule="ground")], "EPSG:25832"))
    b = load_map(p).buildings[0]
    kinds = sorted(s.kind for s in b.surfaces)
    assert kinds == ["ground", "roof", "wall", "wall", "wall", "wall"]
    fp = expected_footprint(CORNERS)
    for s in b.surfaces:
        assert s.vertices.shape[1] == 3
        corners = shapely.MultiPoint(fp.exterior.coords)
        if s.kind != "wall":  # ground and roof rings lie over the footprint's corners
            assert shapely.MultiPoint(s.vertices[:, :2]).hausdorff_distance(corners) < 1e-6
        assert set(np.round(s.vertices[:, 2], 6)) <= {110.0, 122.0}
    walls = [s for s in b.surfaces if s.kind == "wall"]
    assert all(len(w.vertices) == 4 for w in walls)


@pytest.mark.parametrize("version", ["1.0", "2.0", "3.0"])
def test_building_parts_are_merged_into_their_building(tmp_path, version):
    part_tag = "bldg:BuildingPart"
    wrap = "bldg:buildingPart" if version == "3.0" else "bldg:consistsOfBuildingPart"
    a = rect(E0, N0, 10, 8)
    b = rect(E0 + 10, N0, 6, 8)
    parts = [building_xml(version, "P1", a, rule="ground", part_tag=part_tag),
             building_xml(version, "P2", b, h=20.0, rule="walls", part_tag=part_tag)]
    bldg = f'<bldg:Building gml:id="B1">{"".join(f"<{wrap}>{x}</{wrap}>" for x in parts)}</bldg:Building>'
    p = tmp_path / "parts.gml"
    p.write_text(city_model(version, [bldg], "EPSG:25832"))
    m = load_map(p)
    assert [x.id for x in m.buildings] == ["B1"]
    assert m.buildings[0].footprint.area == pytest.approx(16 * 8, rel=1e-3)
    assert len(m.facades) == 4  # the wall between the parts is inside; the long walls merge
    assert m.buildings[0].height_m == pytest.approx(20.0)


SRS_SPELLINGS = [
    "EPSG:25832",
    "urn:ogc:def:crs:EPSG::25832",
    "urn:ogc:def:crs:EPSG:6.12:25832",
    "urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::7837",
    "urn:ogc:def,crs::EPSG:25832",
    "http://www.opengis.net/def/crs/EPSG/0/25832",
    "http://www.opengis.net/gml/srs/epsg.xml#25832",
    "EPSG:5555",  # ETRS89 / UTM 32N + DHHN92 height (compound, 3D)
    "urn:adv:crs:ETRS89_UTM32*DE_DHHN92_NH",
]


@pytest.mark.parametrize("name", SRS_SPELLINGS)
def test_srs_name_spellings(tmp_path, name):
    crs, _ = parse_srs_name(name)
    assert crs.to_epsg() == 25832
    p = tmp_path / "b.gml"
    p.write_text(city_model("2.0", [building_xml("2.0", "B1", CORNERS)], name))
    m = load_map(p)
    assert m.source_crs == "EPSG:25832"
    assert m.buildings[0].footprint.hausdorff_distance(expected_footprint(CORNERS)) < 1e-6


def test_srs_name_on_the_geometry_only(tmp_path):
    xml = city_model("1.0", [building_xml("1.0", "B1", CORNERS, srs_attr=' srsName="EPSG:25832"')])
    p = tmp_path / "b.gml"
    p.write_text(xml)
    assert load_map(p).source_crs == "EPSG:25832"


def test_no_crs_needs_map_crs(tmp_path):
    p = tmp_path / "nocrs.gml"
    p.write_text(city_model("1.0", [building_xml("1.0", "B1", CORNERS)]))
    with pytest.raises(MapFormatError, match=r"nocrs\.gml: .*no srsName.*--map-crs") as err:
        load_map(p)
    assert "\n" not in str(err.value)
    m = load_map(p, crs="EPSG:25832")
    assert m.buildings[0].footprint.hausdorff_distance(expected_footprint(CORNERS)) < 1e-6


def test_unknown_srs_name_is_an_error(tmp_path):
    p = tmp_path / "b.gml"
    p.write_text(city_model("2.0", [building_xml("2.0", "B1", CORNERS)], "my-local-grid"))
    with pytest.raises(MapFormatError, match="srsName 'my-local-grid'"):
        load_map(p)


def test_file_without_buildings(tmp_path):
    p = tmp_path / "empty.gml"
    p.write_text(city_model("2.0", [], "EPSG:25832"))
    with pytest.raises(MapFormatError, match=r"empty\.gml: CityGML file without buildings"):
        load_map(p)


def test_malformed_citygml_names_the_line(tmp_path):
    text = city_model("2.0", [building_xml("2.0", "B1", CORNERS)], "EPSG:25832")
    text = text.replace("</gml:posList>", "", 1)
    p = tmp_path / "bad.gml"
    p.write_text(text)
    with pytest.raises(MapFormatError, match=r"bad\.gml: malformed XML at line \d+"):
        load_map(p)


# ------------------------------------------------------------------------------------------- axis order
def _town(angle_deg: float) -> list[np.ndarray]:
    """Corners (UTM 32N m) of 5 houses, all rotated by angle_deg."""
    return [rect(E0 + 40 * i, N0 + 25 * (i % 2), 14, 9, angle_deg) for i in range(5)]


def _to_latlon(corners_utm: np.ndarray) -> np.ndarray:
    lat, lon = to_wgs84("EPSG:32632", corners_utm[:, 0], corners_utm[:, 1])
    return np.c_[lon, lat]  # x = lon, y = lat


@pytest.mark.parametrize(("angle", "order"), [(28.0, "en"), (28.0, "ne"), (0.0, "ne"), (-61.0, "en")])
def test_epsg4326_axis_order_is_detected(tmp_path, angle, order):
    # GML 3 says EPSG:4326 is lat lon ("ne"); many files write lon lat ("en"). Rotated houses are decided by
    # their right angles; axis-aligned ones fall back to the authority order (lat lon).
    houses = [_to_latlon(c) for c in _town(angle)]
    members = [building_xml("2.0", f"H{i}", c, rule="ground", order=order) for i, c in enumerate(houses)]
    p = tmp_path / "town.gml"
    p.write_text(city_model("2.0", members, "EPSG:4326"))
    m = load_map(p)
    assert m.crs == "EPSG:32632"
    for b, c in zip(m.buildings, _town(angle), strict=True):
        assert b.footprint.hausdorff_distance(Polygon(c)) < 1e-3


def test_axis_aligned_lon_lat_falls_back_to_the_authority_order(tmp_path):
    # the documented limit of the rule: nothing in such data says lon lat, so it is read as lat lon
    # (lat 8.4, lon 49: UTM zone 39N instead of 32N)
    houses = [_to_latlon(c) for c in _town(0.0)]
    p = tmp_path / "town.gml"
    members = [building_xml("2.0", f"H{i}", c, order="en") for i, c in enumerate(houses)]
    p.write_text(city_model("2.0", members, "EPSG:4326"))
    assert load_map(p).crs == "EPSG:32639"


@pytest.mark.parametrize("order", ["en", "ne"])
def test_gauss_krueger_order_decided_by_the_area_of_use(tmp_path, order):
    # EPSG:31467's authority order is northing, easting; real files write easting first
    # (DHDN → WGS 84 without the BeTA2007 grid is a Helmert fit good to 1–3 m: go back the same way)
    utm = np.asarray(expected_footprint(CORNERS).exterior.coords)[:4]
    gk = np.array(transform("EPSG:32632", "EPSG:31467", utm[:, 0], utm[:, 1])).T
    p = tmp_path / "gk.gml"
    p.write_text(city_model("1.0", [building_xml("1.0", "B1", gk, order=order)]))
    m = load_map(p, crs="EPSG:31467")
    assert m.source_crs == "EPSG:31467"
    assert m.buildings[0].footprint.hausdorff_distance(Polygon(utm)) < 1e-3


# -------------------------------------------------------------------------------------------- real data
@pytest.mark.realdata
def test_real_daxlanden_lod2(real_data):
    path = real_data / "citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml"
    with pytest.raises(MapFormatError, match="--map-crs"):
        load_map(path)
    m = load_map(path, crs="EPSG:31467")
    assert m.format == "citygml-1.0" and m.crs == "EPSG:32632" and m.source_crs == "EPSG:31467"
    assert len(m.buildings) == 95
    kinds = [s.kind for b in m.buildings for s in b.surfaces]
    assert (kinds.count("ground"), kinds.count("wall"), kinds.count("roof")) == (95, 504, 146)
    # PROVENANCE: lon 8.33292–8.33631, lat 48.99811–49.00043, z 113.95–139.81 m
    lat, lon = to_wgs84(m.crs, np.array(m.bounds[0::2]), np.array(m.bounds[1::2]))
    assert 48.9979 < lat.min() < lat.max() < 49.0006 and 8.3327 < lon.min() < lon.max() < 8.3365
    z = np.concatenate([s.vertices[:, 2] for b in m.buildings for s in b.surfaces])
    assert z.min() == pytest.approx(113.955, abs=0.01) and z.max() == pytest.approx(139.809, abs=0.01)
    assert all(0 < b.height_m < 26 for b in m.buildings)
    assert len(m.facades) > 95 and m.warnings == ()
    # every footprint lies under its roofs, and the walls stand on its outline (their bottom edges, within
    # 5 cm of each wall's lowest z, lie within 1 cm of the footprint's boundary)
    for b in m.buildings:
        roofs = shapely.union_all([shapely.Polygon(s.vertices[:, :2]).buffer(0) for s in b.surfaces
                                   if s.kind == "roof"])
        assert roofs.intersection(b.footprint).area >= 0.999 * b.footprint.area, b.id
        bottoms = np.concatenate([s.vertices[s.vertices[:, 2] <= s.vertices[:, 2].min() + 0.05, :2]
                                  for s in b.surfaces if s.kind == "wall"])
        assert shapely.distance(b.footprint.boundary, shapely.points(bottoms)).max() <= 0.01, b.id


@pytest.mark.realdata
def test_real_innenstadt_ost_is_lon_lat(real_data):
    m = load_map(real_data / "citygml_karlsruhe_g3m/innenstadt_ost_4326_lod2.gml")
    assert m.format == "citygml-2.0" and m.crs == "EPSG:32632" and m.source_crs == "EPSG:4326"
    assert len(m.buildings) == 345
    kinds = [s.kind for b in m.buildings for s in b.surfaces]
    assert (kinds.count("ground"), kinds.count("wall"), kinds.count("roof")) == (345, 3205, 345)
    # PROVENANCE: lon 8.4037–8.4176, lat 49.0057–49.0167 (read as lat lon it would be in Somalia)
    lat, lon = to_wgs84(m.crs, np.array(m.bounds[0::2]), np.array(m.bounds[1::2]))
    assert 49.0056 < lat.min() < lat.max() < 49.0168 and 8.4036 < lon.min() < lon.max() < 8.4177
    assert max(b.height_m for b in m.buildings) <= 42.0
