"""Association recall and precision of the interval methods on simulated data (docs/evaluation.md).

The truth is what ``hybridloc simulate`` recorded (``simulation/facade_hits.py``): the published facades
(``facades.csv``), per frame how many returns hit each (``facade_hits.csv``) and per return the facade it hit
(``velodyne_points/facades/*.bin``). The run records per frame its matches (``match_facades``,
``match_support``, ``match_sample`` of ``estimates.csv``: the matched facades' endpoints and a sample of the
scan indices of each match's supporting returns).

- A facade is **seen** in a frame when it can give the box stage at least the preset's minimum support
  (``hybrid.hough`` of the run's ``config.yaml``: 150 for ``authors-code``): its returns in the default height
  band and range (``band_hits``) times the share of the frame's band returns the box stage keeps
  (min(1, ``max_boxes`` / band returns): its uniform subsampling), and it is at least the preset's minimum
  facade length long (shorter ones never constrain the pose alone).
- **Recall** = Σ seen facades that some match of the frame names ÷ Σ seen facades, over the scored frames
  the method did not fail. A match names several facades when one line was extracted for collinear facades
  sharing its boxes (their stripes are hulled into one constraint); ``assoc_seen_matched_primary`` counts
  only the facade each line was extracted for.
- A match is **correct** when more than half of its sampled supporting returns hit one of the facades it
  names; **precision** = Σ correct matches ÷ Σ matches.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

#: endpoints of a match's facade and of a facades.csv row are the same facade within this (m, 4D distance)
IDENTITY_TOL_M = 0.01

#: the metric keys (all None / absent where they do not apply)
ASSOCIATION_KEYS = (
    "association_recall",
    "association_precision",
    "assoc_frames",
    "assoc_seen_facades",
    "assoc_seen_matched",
    "assoc_seen_matched_primary",
    "assoc_matches",
    "assoc_matches_correct",
    "assoc_matches_unknown_facade",
)


@dataclass(frozen=True)
class AssociationTruth:
    """What the simulator recorded: ``facades`` (facades.csv), ``hits`` (facade_hits.csv), the directory of
    the per-return files, the sensor profile's kind."""

    facades: pd.DataFrame
    hits: pd.DataFrame
    returns_dir: Path
    scans_dir: Path
    sensor: str
    band_m: tuple[float, float]
    max_range_m: float

    @property
    def sensor_kind(self) -> str:
        from ..sensors import PROFILES

        return PROFILES[self.sensor].kind if self.sensor in PROFILES else "3d"

    def returns(self, frame: int) -> np.ndarray | None:
        """(N,) int32 facade index of each return of the frame (−1: none), or None without the file."""
        path = self.returns_dir / f"{frame:010d}.bin"
        return np.fromfile(path, dtype="<i4") if path.is_file() else None

    def band_returns(self, frame: int) -> int | None:
        """Returns of the frame's sweep the box stage keeps before its subsampling (the band and range of
        ``band_hits``), or None without the sweep."""
        from ..sensors import PROFILES

        path = self.scans_dir / f"{frame:010d}.bin"
        if not path.is_file() or self.sensor not in PROFILES:
            return None
        p = np.fromfile(path, dtype="<f4").reshape(-1, 4).astype(float)
        h = p[:, 2] + PROFILES[self.sensor].mount_height_m
        hor = np.hypot(p[:, 0], p[:, 1])
        keep = (h >= self.band_m[0]) & (h <= self.band_m[1]) & (hor > 1e-6) & (hor <= self.max_range_m)
        return int(keep.sum())


def _dataset_dir(dataset: str | None, results_dir: Path) -> Path | None:
    if not dataset:
        return None
    p = Path(dataset)
    for cand in (p, results_dir / p, results_dir.parent / p):
        if (cand / "scenario.yaml").is_file():
            return cand
    return None


def load_truth(dataset: str | None, results_dir: Path) -> AssociationTruth | None:
    """The simulator's record of a results directory's dataset, or None (not a scenario, or one written
    before the record existed)."""
    root = _dataset_dir(dataset, results_dir)
    if root is None:
        return None
    import yaml

    try:
        spec = yaml.safe_load((root / "scenario.yaml").read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    rec = spec.get("facade_hits")
    if not isinstance(rec, dict) or not spec.get("facades"):
        return None
    fpath, hpath = root / str(spec["facades"]), root / str(rec.get("file", "facade_hits.csv"))
    if not (fpath.is_file() and hpath.is_file()):
        log.warning("%s: scenario.yaml names %s and %s, but they are missing; no association metrics",
                    root, fpath.name, hpath.name)
        return None
    facades = pd.read_csv(fpath, dtype={"building": str})
    hits = pd.read_csv(hpath)
    drive = root / str(spec.get("drive", ""))
    returns_dir = drive / str(rec.get("returns", "velodyne_points/facades"))
    band = tuple(float(v) for v in rec.get("band_m", (1.8, 4.0)))
    return AssociationTruth(facades, hits, returns_dir, drive / "velodyne_points" / "data",
                            str(spec.get("sensor", "")), band, float(rec.get("max_range_m", 60.0)))


def _thresholds(config: dict | None, truth: AssociationTruth) -> tuple[int, float, int]:
    """(minimum support, minimum facade length (m), max_boxes) of the run's interval configuration."""
    from ..config.methods import HybridConfig

    try:
        h = HybridConfig.model_validate((config or {}).get("hybrid") or {})
    except Exception as exc:  # a config.yaml of another version: the defaults, said so
        log.warning("config.yaml: hybrid section not readable (%s); association thresholds of the defaults",
                    str(exc).splitlines()[0])
        h = HybridConfig()
    if tuple(h.ground_band_m) != truth.band_m or float(h.max_range_m) != truth.max_range_m:
        log.warning("the run's height band %s / range %.0f m differ from the simulator's record of the facade "
                    "hits (%s / %.0f m): 'seen' is judged on the record's", tuple(h.ground_band_m),
                    h.max_range_m, truth.band_m, truth.max_range_m)
    r = h.hough.resolved(truth.sensor_kind)
    return int(r["min_support"]), float(r["min_facade_length_m"]), int(h.max_boxes)


def _split(cell) -> list[str]:
    if not isinstance(cell, str) or not cell.strip():
        return []
    return cell.split(";")


def per_frame_seen(truth: AssociationTruth, config: dict | None, frames=None) -> dict[int, set[int]]:
    """Frame → the facades.csv ids *seen* in it (module docstring), over ``frames`` (default: all recorded)."""
    min_support, min_len, max_boxes = _thresholds(config, truth)
    fac = truth.facades
    ids = fac["facade"].to_numpy(np.int64)
    long = dict(zip(ids.tolist(), (fac["length_m"].to_numpy(float) >= min_len).tolist(), strict=True))
    h = truth.hits if frames is None else truth.hits[truth.hits["frame"].isin(frames)]
    # the box stage keeps a uniform subset of max_boxes of a frame's band returns: a facade's expected boxes
    keep = {}
    for f in np.unique(h["frame"].to_numpy(np.int64)).tolist():
        n = truth.band_returns(f)
        keep[f] = min(1.0, max_boxes / n) if n else 1.0
    expected = h["band_hits"].to_numpy(float) * h["frame"].map(keep).to_numpy(float)
    seen_rows = h[(expected >= min_support) & h["facade"].map(long).fillna(False).astype(bool).to_numpy()]
    return {int(k): v for k, v in seen_rows.groupby("frame")["facade"].apply(set).to_dict().items()}


def per_frame_association(t: pd.DataFrame, truth: AssociationTruth, config: dict | None) -> pd.DataFrame | None:
    """Per scored, not failed frame of one method: ``seen``, ``seen_matched``, ``matches``, ``correct``,
    ``unknown`` (matches naming at least one facade that is not in facades.csv: the run's map is not the
    published one, or was loaded with other facade settings). None when the method records no
    matches (no ``match_facades`` column)."""
    if "match_facades" not in t.columns or "match_sample" not in t.columns:
        return None
    from scipy.spatial import cKDTree

    fac = truth.facades
    tree = cKDTree(fac[["x1_m", "y1_m", "x2_m", "y2_m"]].to_numpy(float))
    ids = fac["facade"].to_numpy(np.int64)
    s = t[t["scored"].to_numpy() & (t["status"] != "failed").to_numpy()]
    seen_by_frame = per_frame_seen(truth, config, s["frame"].astype(np.int64))
    rows = []
    for frame, cell_f, cell_s in zip(s["frame"].to_numpy(np.int64), s["match_facades"], s["match_sample"],
                                     strict=True):
        seen = seen_by_frame.get(int(frame), set())
        matched: set[int] = set()
        primary: set[int] = set()
        correct = unknown = 0
        matches = _split(cell_f)
        samples = _split(cell_s)
        per_point = truth.returns(int(frame)) if matches else None
        for k, m in enumerate(matches):
            named = set()
            pieces = m.split("|")
            for p, piece in enumerate(pieces):
                xy = np.array(piece.split(), dtype=float)
                d, j = tree.query(xy) if len(xy) == 4 else (np.inf, -1)
                if d <= IDENTITY_TOL_M:
                    named.add(int(ids[j]))
                    if p == 0:
                        primary.add(int(ids[j]))
            if len(named) < len(pieces):
                unknown += 1
            matched |= named
            sample = np.array(samples[k].split(), dtype=np.int64) if k < len(samples) else np.zeros(0, np.int64)
            if per_point is not None and len(sample) and named:
                inside = sample[(sample >= 0) & (sample < len(per_point))]
                on = np.isin(per_point[inside], list(named)).sum()
                correct += int(on > 0.5 * len(sample))
        rows.append((int(frame), len(seen), len(seen & matched), len(seen & primary), len(matches), correct,
                     unknown))
    return pd.DataFrame(rows, columns=["frame", "seen", "seen_matched", "seen_primary", "matches", "correct",
                                       "unknown"])


def association_metrics(per: pd.DataFrame) -> dict[str, Any]:
    """The metric keys of :data:`ASSOCIATION_KEYS` from :func:`per_frame_association`'s table."""
    seen, sm = int(per["seen"].sum()), int(per["seen_matched"].sum())
    m, c = int(per["matches"].sum()), int(per["correct"].sum())
    return {
        "association_recall": sm / seen if seen else None,
        "association_precision": c / m if m else None,
        "assoc_frames": int(len(per)),
        "assoc_seen_facades": seen,
        "assoc_seen_matched": sm,
        "assoc_seen_matched_primary": int(per["seen_primary"].sum()),
        "assoc_matches": m,
        "assoc_matches_correct": c,
        "assoc_matches_unknown_facade": int(per["unknown"].sum()),
    }
