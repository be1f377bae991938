"""benchmarks/check_docs.py, without measuring: the claims' comparisons, the registry's consistency and the
doc markers (every registered figure has its marker in its doc; no doc names an unknown figure)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cd():
    spec = importlib.util.spec_from_file_location("check_docs", ROOT / "benchmarks" / "check_docs.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["check_docs"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_claims_compare_as_stated(cd):
    assert cd.Claim(100.0, 0.0, "at_least").holds(100.0) and not cd.Claim(100.0, 0.0, "at_least").holds(99.99)
    assert cd.Claim(85.0, 3.0).holds(82.0) and cd.Claim(85.0, 3.0).holds(88.0) and not cd.Claim(85.0, 3.0).holds(88.1)
    assert cd.Claim(2.0, 0.5, "at_most").holds(2.5) and not cd.Claim(2.0, 0.5, "at_most").holds(2.51)
    assert not cd.Claim(0.0, 1.0).holds(float("nan"))


def test_registry_is_consistent_and_every_marker_is_in_place(cd):
    ids = [f.id for f in cd.FIGURES]
    assert len(ids) == len(set(ids))
    for f in cd.FIGURES:
        assert (ROOT / f.doc).is_file(), f.doc
        assert f.part_of in ("", *ids) and f.full.n >= f.short.n >= 1, f.id
    assert cd.check_markers() == []


def test_a_failing_or_crashing_measurement_fails_the_run(cd, tmp_path, monkeypatch):
    def good(n, work):
        return {"value": 100.0}

    def bad(n, work):
        return {"value": 99.0}

    def crash(n, work):
        raise RuntimeError("boom")

    figs = tuple(
        cd.Figure(name, "docs/interval.md", name, "%", fn, cd.Form(2, cd.Claim(100.0, 0.0, "at_least")),
                  cd.Form(1, cd.Claim(100.0, 0.0, "at_least")))
        for name, fn in (("t.good", good), ("t.bad", bad), ("t.crash", crash))
    )
    monkeypatch.setattr(cd, "FIGURES", figs)
    monkeypatch.setattr(cd, "check_markers", lambda figures=None: [])
    res = cd.run_checks(True, out=tmp_path, echo=lambda s: None)
    assert not res["passed"]
    rows = {r["id"]: r for r in res["figures"]}
    assert rows["t.good"]["passed"] and not rows["t.bad"]["passed"] and not rows["t.crash"]["passed"]
    assert rows["t.crash"]["error"] == "RuntimeError: boom" and rows["t.bad"]["n"] == 1
    assert json.loads((tmp_path / "short.json").read_text())["passed"] is False
    monkeypatch.setattr(cd, "FIGURES", figs[:1])
    assert cd.run_checks(False, out=tmp_path, echo=lambda s: None)["passed"]
