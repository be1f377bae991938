"""Shared test fixtures.

``real_data``: the root of the real third-party data (``hybridloc_cli.paths.data_root``). Tests that use
it skip locally when it is absent, but fail when ``CI=true`` — CI must exercise the real files.
``papers``: the directory of the two papers' texts, under the same rule. :func:`skip_unless_ci` is the rule
itself for any other prerequisite (a dev dependency such as codac, which CI installs).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hybridloc_cli.paths import data_root, describe_data_root


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


def skip_unless_ci(why: str) -> None:
    """Skip the test locally because of ``why``; under ``CI=true`` fail instead (CI must run it)."""
    if in_ci():
        pytest.fail(f"{why} but CI=true: it must be there")
    pytest.skip(why)


@pytest.fixture(scope="session")
def real_data() -> Path:
    root = data_root()
    if root is None:
        skip_unless_ci(f"real data not found ({describe_data_root()})")
    return root


def _papers_dir() -> Path:
    root = data_root()
    cands = [Path(__file__).resolve().parents[1].parent / "shared" / "papers", Path("/work/shared/papers")]
    if root is not None:
        cands.insert(0, root.parent / "papers")
    return next((p for p in cands if p.is_dir()), cands[-1])


@pytest.fixture(scope="session")
def papers() -> Path:
    """The papers' text extractions (``000_*.txt`` interval paper, ``001_*.txt`` fusion paper)."""
    p = _papers_dir()
    if not p.is_dir():
        skip_unless_ci(f"paper texts not found at {p}")
    return p


@pytest.fixture(scope="session")
def rng_seed() -> int:
    return 12345
