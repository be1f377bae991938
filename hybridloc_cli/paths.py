"""Where hybridloc finds the real third-party data it never copies.

The data root is, in this order: the ``HYBRIDLOC_DATA`` environment variable; ``../shared/data`` next to the
repository (the layout of the project's workspace); ``/work/shared/data`` (the same workspace seen from a
clone placed elsewhere). Configuration files may write ``${HYBRIDLOC_DATA}/…`` in their paths.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
CANDIDATES = (REPO_ROOT.parent / "shared" / "data", Path("/work/shared/data"))


def data_root() -> Path | None:
    """The data root, or None when there is none. An explicit ``HYBRIDLOC_DATA`` wins even if it is missing
    (then None): a wrong setting must not silently fall back to other data."""
    env = os.environ.get("HYBRIDLOC_DATA")
    if env:
        p = Path(env).expanduser()
        return p.resolve() if p.is_dir() else None
    for p in CANDIDATES:
        if p.is_dir():
            return p.resolve()
    return None


def describe_data_root() -> str:
    """Where the data root comes from, for messages."""
    env = os.environ.get("HYBRIDLOC_DATA")
    if env:
        return f"$HYBRIDLOC_DATA={env}" + ("" if Path(env).is_dir() else " (does not exist)")
    root = data_root()
    return str(root) if root else f"none of {', '.join(str(p) for p in CANDIDATES)} exists"


def expand(path: str) -> str:
    """``${HYBRIDLOC_DATA}`` (and ``~``, other environment variables) in a configured path."""
    root = data_root()
    if "${HYBRIDLOC_DATA}" in path or "$HYBRIDLOC_DATA" in path:
        path = path.replace("${HYBRIDLOC_DATA}", str(root or "${HYBRIDLOC_DATA}"))
        path = path.replace("$HYBRIDLOC_DATA", str(root or "$HYBRIDLOC_DATA"))
    return os.path.expanduser(os.path.expandvars(path))
