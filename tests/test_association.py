"""Association recall / precision: the simulator's record of the facades the returns hit, the matches the
interval methods write, and eval's metrics computed from both (evaluation/association.py)."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pandas as pd
import pytest
import yaml

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import MapConfig, RunConfig
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.evaluation.metrics import evaluate
from hybridloc_cli.evaluation.runner import run
from hybridloc_cli.simulation import simulate

METHODS = ["hybrid", "unbounded"]


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    cfg = SimulationConfig.model_validate({"frames": 3, "seed": 7, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}})
    scenario = simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")
    out = tmp_path_factory.mktemp("res") / "res"
    run(scenario, RunConfig(), out, methods=METHODS)
    return scenario, out


def _drive_dir(scenario):
    spec = yaml.safe_load((scenario / "scenario.yaml").read_text())
    return scenario / spec["drive"], spec


def _eval(path, capsys) -> dict:
    try:
        main(["eval", str(path), "--format", "json", "--no-plots"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    return json.loads(capsys.readouterr().out)


def test_attributed_returns_lie_on_their_published_facade(drive):
    """Every attributed return, placed with the true pose, lies within the map bound (per axis, so √2 of it
    across the wall), the generalisation tolerance and the range noise of its published facade, and faces
    it; facade_hits.csv is the per-return files counted."""
    scenario, _ = drive
    ddir, spec = _drive_dir(scenario)
    fac = pd.read_csv(scenario / "facades.csv")
    hits = pd.read_csv(scenario / "facade_hits.csv")
    truth = pd.read_csv(scenario / "truth.csv")
    a1, a2 = fac[["x1_m", "y1_m"]].to_numpy(), fac[["x2_m", "y2_m"]].to_numpy()
    bound = spec["map_error"]["pos_bound_m"] * np.sqrt(2) + spec["facade_hits"]["tolerance_m"] + 0.2
    total = 0
    for i in range(spec["frames"]):
        pts = np.fromfile(ddir / "velodyne_points" / "data" / f"{i:010d}.bin", dtype=np.float32).reshape(-1, 4)
        ids = np.fromfile(ddir / "velodyne_points" / "facades" / f"{i:010d}.bin", dtype="<i4")
        assert len(ids) == len(pts)
        sel = ids >= 0
        total += int(sel.sum())
        x, y, yaw = truth.loc[i, ["easting_m", "northing_m", "yaw_rad"]]
        c, s = np.cos(yaw), np.sin(yaw)
        p = pts[sel, :2].astype(float)
        w = np.c_[x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]]
        f = ids[sel]
        d = a2[f] - a1[f]
        t = np.clip(np.einsum("ij,ij->i", w - a1[f], d) / np.einsum("ij,ij->i", d, d), 0, 1)
        dist = np.linalg.norm(w - a1[f] - t[:, None] * d, axis=1)
        assert dist.max() < bound, (i, dist.max())
        normal = np.c_[d[:, 1], -d[:, 0]]
        assert np.all(np.einsum("ij,ij->i", normal, np.array([x, y]) - a1[f]) > 0)  # seen from outside
        ids_f, counts = np.unique(f, return_counts=True)
        rec = hits[hits["frame"] == i].set_index("facade")["hits"]
        assert rec.to_dict() == dict(zip(ids_f.tolist(), counts.tolist(), strict=True))
    assert total > 1000  # the scene has walls in view


def _hand_count(scenario, results, method, min_support=150, min_len=3.0):
    """Recall and precision recounted from the files with plain loops (exact endpoint strings)."""
    ddir, _ = _drive_dir(scenario)
    key = {}
    length = {}
    with open(scenario / "facades.csv") as fh:
        for r in csv.DictReader(fh):
            key[" ".join(f"{float(r[k]):.4f}" for k in ("x1_m", "y1_m", "x2_m", "y2_m"))] = int(r["facade"])
            length[int(r["facade"])] = float(r["length_m"])
    def kept_share(frame):  # the box stage's subsampling to max_boxes = 20 000 of the band returns
        p = np.fromfile(ddir / "velodyne_points" / "data" / f"{frame:010d}.bin", dtype=np.float32).reshape(-1, 4)
        h = p[:, 2] + 1.73  # hdl64 mount height
        n = np.sum((h >= 1.8) & (h <= 4.0) & (np.hypot(p[:, 0], p[:, 1]) <= 60.0))
        return min(1.0, 20000 / n)

    seen = {}
    with open(scenario / "facade_hits.csv") as fh:
        for r in csv.DictReader(fh):
            frame = int(r["frame"])
            if (int(r["band_hits"]) * kept_share(frame) >= min_support
                    and length[int(r["facade"])] >= min_len):
                seen.setdefault(frame, set()).add(int(r["facade"]))
    n_seen = n_seen_matched = n_matches = n_correct = 0
    with open(results / method / "estimates.csv") as fh:
        for r in csv.DictReader(fh):
            frame = int(r["frame"])
            ids = np.fromfile(ddir / "velodyne_points" / "facades" / f"{frame:010d}.bin", dtype="<i4")
            matched = set()
            groups = r["match_facades"].split(";") if r["match_facades"] else []
            samples = r["match_sample"].split(";") if r["match_sample"] else []
            for g, smp in zip(groups, samples, strict=True):
                named = {key[p] for p in g.split("|") if p in key}
                matched |= named
                idx = [int(v) for v in smp.split()]
                on = sum(1 for v in idx if ids[v] in named)
                n_matches += 1
                n_correct += on > len(idx) / 2
            s = seen.get(frame, set())
            n_seen += len(s)
            n_seen_matched += len(s & matched)
    return n_seen, n_seen_matched, n_matches, n_correct


def test_eval_association_matches_a_hand_count(drive, capsys):
    scenario, out = drive
    got = _eval(out, capsys)["methods"]
    for method in METHODS:
        m = got[method]
        n_seen, n_sm, n_m, n_c = _hand_count(scenario, out, method)
        assert n_seen > 0 and n_m > 0  # not a vacuous scene
        assert (m["assoc_seen_facades"], m["assoc_seen_matched"], m["assoc_matches"],
                m["assoc_matches_correct"]) == (n_seen, n_sm, n_m, n_c)
        assert m["association_recall"] == pytest.approx(n_sm / n_seen)
        assert m["association_precision"] == pytest.approx(n_c / n_m)
        assert 0.0 <= m["association_recall"] <= 1.0 and 0.0 <= m["association_precision"] <= 1.0
    assert got["hybrid"]["association_precision"] > 0.5  # the simulated drive is mostly associated right
    md = evaluate(out)
    assert "assoc_seen" in md.per_frame["hybrid"].columns


def _first_match_row(path):
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows = np.flatnonzero(df["match_facades"].str.len() > 0)
    assert len(rows), "no frame with a match"
    return df, int(rows[0])


def test_a_wrong_association_lowers_precision(drive, tmp_path, capsys):
    """The first match is re-pointed at a facade its returns did not hit (another building's, with the
    supporting returns unchanged): exactly that match turns incorrect."""
    scenario, out = drive
    before = _eval(out, capsys)["methods"]["hybrid"]
    bad = tmp_path / "res"
    shutil.copytree(out, bad)
    (bad / "run.json").write_text(json.dumps({**json.loads((out / "run.json").read_text()),
                                              "dataset": str(scenario)}))
    df, i = _first_match_row(bad / "hybrid" / "estimates.csv")
    ddir, _ = _drive_dir(scenario)
    ids = np.fromfile(ddir / "velodyne_points" / "facades" / f"{int(df.loc[i, 'frame']):010d}.bin", dtype="<i4")
    fac = pd.read_csv(scenario / "facades.csv", dtype={"building": str})
    groups = df.loc[i, "match_facades"].split(";")
    first = [int(v) for v in df.loc[i, "match_sample"].split(";")[0].split()]
    hit = set(ids[first].tolist())
    other = fac[~fac["facade"].isin(hit)].iloc[0]
    groups[0] = " ".join(f"{other[k]:.4f}" for k in ("x1_m", "y1_m", "x2_m", "y2_m"))
    df.loc[i, "match_facades"] = ";".join(groups)
    df.to_csv(bad / "hybrid" / "estimates.csv", index=False)
    after = _eval(bad, capsys)["methods"]["hybrid"]
    assert after["assoc_matches"] == before["assoc_matches"]
    was_correct = before["assoc_matches_correct"] - after["assoc_matches_correct"]
    assert was_correct == 1  # the first match was right before and is wrong now
    assert after["association_precision"] < before["association_precision"]
    assert after["association_recall"] <= before["association_recall"]


def test_a_moved_facade_in_the_run_map_is_a_wrong_match(drive, tmp_path, capsys):
    """Run on a map whose matched building was moved by 0.4 m (inside the bounds, so it is still matched):
    its facades are not the published ones the returns hit, so those matches count as wrong."""
    from lxml import etree

    scenario, out = drive
    df, i = _first_match_row(out / "hybrid" / "estimates.csv")
    fac = pd.read_csv(scenario / "facades.csv", dtype={"building": str})
    x1, y1 = (float(v) for v in df.loc[i, "match_facades"].split(";")[0].split("|")[0].split()[:2])
    row = fac.iloc[int(np.argmin(np.hypot(fac["x1_m"] - x1, fac["y1_m"] - y1)))]
    tree = etree.parse(str(scenario / "map.osm"))
    root = tree.getroot()
    way = root.find(f"way[@id='{row['building'].split('/')[1]}']")
    refs = {nd.get("ref") for nd in way.iter("nd")}
    for node in root.iter("node"):
        if node.get("id") in refs:
            lat = float(node.get("lat"))
            node.set("lon", f"{float(node.get('lon')) + 0.4 / (111320.0 * np.cos(np.deg2rad(lat))):.9f}")
    moved = tmp_path / "moved.osm"
    tree.write(str(moved))
    res = tmp_path / "res"
    run(scenario, RunConfig(map=MapConfig(path=str(moved))), res, methods=["hybrid"])
    before = _eval(out, capsys)["methods"]["hybrid"]
    after = _eval(res, capsys)["methods"]["hybrid"]
    assert after["assoc_matches_unknown_facade"] >= 1
    assert after["association_precision"] < before["association_precision"]


def test_eval_without_a_simulated_record_omits_the_metrics(drive, tmp_path, capsys):
    _, out = drive
    bare = tmp_path / "res"
    shutil.copytree(out, bare)
    meta = json.loads((out / "run.json").read_text())
    (bare / "run.json").write_text(json.dumps({**meta, "dataset": str(tmp_path / "elsewhere")}))
    got = _eval(bare, capsys)["methods"]["hybrid"]
    assert not any(k.startswith("assoc") for k in got)
    try:
        main(["eval", str(bare), "--format", "md", "--no-plots"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    assert "Association" not in capsys.readouterr().out
