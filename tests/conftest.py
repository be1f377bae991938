"""Shared test fixtures.

``real_data``: the root of the real third-party data (``hybridloc_cli.paths.data_root``). Tests that use
it skip locally when it is absent, but fail when ``CI=true`` — CI must exercise the real files.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hybridloc_cli.paths import data_root, describe_data_root


@pytest.fixture(scope="session")
def real_data() -> Path:
    root = data_root()
    if root is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"real data not found ({describe_data_root()}) but CI=true: it must be there")
        pytest.skip(f"real data not found ({describe_data_root()})")
    return root


@pytest.fixture(scope="session")
def rng_seed() -> int:
    return 12345
