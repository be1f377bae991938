"""Map error: every published facade stays inside the declared bounds of its true wall, for every model,
and the written map.osm holds exactly the published footprints."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from lxml import etree

from hybridloc_cli.config.simulation import CityConfig, MapErrorConfig
from hybridloc_cli.maps.projection import to_map
from hybridloc_cli.simulation.city import procedural_city
from hybridloc_cli.simulation.maperror import facade_errors, publish_map
from hybridloc_cli.simulation.writers import write_osm


@pytest.fixture(scope="module")
def city():
    return procedural_city(CityConfig(blocks_x=3, blocks_y=3), np.random.default_rng(0))  # 3 courtyards


@pytest.mark.parametrize("model", ["lod2", "osm", "kitti-osm"])
def test_every_published_facade_is_inside_the_bounds(city, model):
    cfg = MapErrorConfig(model=model)
    pub = publish_map(city.buildings, cfg, np.random.default_rng(11))
    pos_b, ang_b = cfg.resolved_bounds()
    truth = {b.id: b for b in city.buildings}
    worst = {"pos_m": 0.0, "angle_rad": 0.0, "dropped_m": 0.0, "match_m": 0.0}
    n = 0
    for b in pub.buildings:
        e = facade_errors(truth[b.id].footprint, b.footprint, pub.errors[b.id])
        n += e["facades"]
        for k in worst:
            worst[k] = max(worst[k], e[k])
    assert n > 500
    assert worst["match_m"] < 1e-6  # every published vertex is the image of a true vertex
    assert worst["pos_m"] <= pos_b
    assert worst["angle_rad"] <= np.deg2rad(ang_b)
    assert worst["dropped_m"] <= pos_b
    # the error is real: it uses a good part of the declared bound
    assert worst["pos_m"] > 0.5 * pos_b
    assert worst["angle_rad"] > 0.1 * np.deg2rad(ang_b)


def test_osm_errors_are_regionally_correlated(city):
    cfg = MapErrorConfig(model="osm", jitter_fraction=0.0)
    pub = publish_map(city.buildings, cfg, np.random.default_rng(3))
    c = np.array([pub.errors[b.id].centre for b in pub.buildings])
    t = np.array([pub.errors[b.id].translation for b in pub.buildings])
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    near = (d > 0) & (d < 30)
    far = d > 250
    dt = np.linalg.norm(t[:, None] - t[None], axis=-1)
    assert dt[near].mean() < 0.5 * dt[far].mean()


def test_osm_generalisation_drops_vertices_within_tolerance(city):
    cfg = MapErrorConfig(model="osm", generalisation_m=0.4)
    pub = publish_map(city.buildings, cfg, np.random.default_rng(5))
    n_true = sum(len(shapely.get_coordinates(b.footprint)) for b in city.buildings)
    n_pub = sum(len(shapely.get_coordinates(b.footprint)) for b in pub.buildings)
    assert n_pub < n_true


def test_none_is_the_truth(city):
    pub = publish_map(city.buildings, MapErrorConfig(model="none"), np.random.default_rng(0))
    assert all(
        a.footprint.equals_exact(b.footprint, 0.0) for a, b in zip(pub.buildings, city.buildings, strict=True)
    )


def test_written_osm_holds_the_published_footprints(city, tmp_path):
    pub = publish_map(city.buildings, MapErrorConfig(model="osm"), np.random.default_rng(2))
    path = write_osm(tmp_path / "map.osm", pub.buildings, city.streets, city.crs)
    root = etree.parse(str(path)).getroot()
    nodes = {n.get("id"): (float(n.get("lat")), float(n.get("lon"))) for n in root.iter("node")}
    ways = {w.get("id"): w for w in root.iter("way")}
    by_id = {b.id: b for b in pub.buildings}

    def ring(w):
        ll = np.array([nodes[nd.get("ref")] for nd in w.iter("nd")])
        x, y = to_map(city.crs, ll[:, 0], ll[:, 1])
        return np.column_stack([x, y])

    seen = 0
    for w in ways.values():
        tags = {t.get("k"): t.get("v") for t in w.iter("tag")}
        if "building" in tags:
            poly = shapely.Polygon(ring(w))
            ref = by_id[tags["ref:hybridloc"]]
            assert poly.hausdorff_distance(ref.footprint) < 1e-3  # 9 decimals of a degree ≈ 0.1 mm
            assert float(tags["height"]) == pytest.approx(ref.height_m, abs=0.01)
            seen += 1
    for rel in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in rel.iter("tag")}
        assert tags["type"] == "multipolygon"
        outer = [ring(ways[m.get("ref")]) for m in rel.iter("member") if m.get("role") == "outer"]
        inner = [ring(ways[m.get("ref")]) for m in rel.iter("member") if m.get("role") == "inner"]
        poly = shapely.Polygon(outer[0], inner)
        assert poly.hausdorff_distance(by_id[tags["ref:hybridloc"]].footprint) < 1e-3
        seen += 1
    assert seen == len(pub.buildings) and any(True for _ in root.iter("relation"))
    assert sum(1 for w in ways.values() if any(t.get("k") == "highway" for t in w.iter("tag"))) == len(
        city.streets
    )
