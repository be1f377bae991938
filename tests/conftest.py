"""Shared test fixtures.

``real_data``: the root of the real third-party data (``HYBRIDLOC_DATA`` or ../shared/data). Tests that use
it skip locally when it is absent, but fail when ``CI=true`` — CI must exercise the real files.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

_DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def data_root() -> Path:
    return Path(os.environ.get("HYBRIDLOC_DATA", str(_DEFAULT)))


@pytest.fixture(scope="session")
def real_data() -> Path:
    root = data_root()
    if not root.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"real data not found at {root} (HYBRIDLOC_DATA) but CI=true: it must be there")
        pytest.skip(f"real data not found at {root}")
    return root


@pytest.fixture(scope="session")
def rng_seed() -> int:
    return 12345
