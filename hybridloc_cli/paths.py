"""Where hybridloc finds the real third-party data it never copies, and its own packaged configurations.

The data root is, in this order: the ``HYBRIDLOC_DATA`` environment variable; ``../shared/data`` next to the
repository (when running from a source checkout: the layout of the project's workspace); ``../shared/data``
relative to the current directory. Nothing else: a clone or an installed wheel elsewhere sets
``HYBRIDLOC_DATA``. Configuration files may write ``${HYBRIDLOC_DATA}/…`` in their paths.

The configurations (``configs/*.yaml``) are package data, ``hybridloc_cli/configs`` (:func:`configs_dir`), so
an installed wheel can ``reproduce`` and ``bench``; in the repository that folder is a link to ``configs/``,
the one copy, which users name on the command line (``--config configs/paper_osm.yaml``).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

#: the source checkout this package lives in, or None for an installed package (no pyproject.toml above it)
REPO_ROOT: Path | None = Path(__file__).resolve().parents[1]
if not (REPO_ROOT / "pyproject.toml").is_file():
    REPO_ROOT = None


def candidates() -> tuple[Path, ...]:
    """The ``../shared/data`` folders looked at when ``HYBRIDLOC_DATA`` is not set, in order."""
    found = [] if REPO_ROOT is None else [REPO_ROOT.parent / "shared" / "data"]
    here = Path.cwd().parent / "shared" / "data"
    return tuple(dict.fromkeys([*found, here]))


def data_root() -> Path | None:
    """The data root, or None when there is none. An explicit ``HYBRIDLOC_DATA`` wins even if it is missing
    (then None): a wrong setting must not silently fall back to other data."""
    env = os.environ.get("HYBRIDLOC_DATA")
    if env:
        p = Path(env).expanduser()
        return p.resolve() if p.is_dir() else None
    for p in candidates():
        if p.is_dir():
            return p.resolve()
    return None


def describe_data_root() -> str:
    """Where the data root comes from, for messages."""
    env = os.environ.get("HYBRIDLOC_DATA")
    if env:
        return f"$HYBRIDLOC_DATA={env}" + ("" if Path(env).is_dir() else " (does not exist)")
    root = data_root()
    return str(root) if root else f"$HYBRIDLOC_DATA unset and none of {', '.join(map(str, candidates()))} exists"


def expand(path: str) -> str:
    """``${HYBRIDLOC_DATA}`` (and ``~``, other environment variables) in a configured path."""
    root = data_root()
    if "${HYBRIDLOC_DATA}" in path or "$HYBRIDLOC_DATA" in path:
        path = path.replace("${HYBRIDLOC_DATA}", str(root or "${HYBRIDLOC_DATA}"))
        path = path.replace("$HYBRIDLOC_DATA", str(root or "$HYBRIDLOC_DATA"))
    return os.path.expanduser(os.path.expandvars(path))


def configs_dir() -> Path:
    """The packaged configurations (``paper_*.yaml``, ``indoor_*.yaml``, …): ``hybridloc_cli/configs``, in an
    installed wheel as in the repository (where it links to ``configs/``)."""
    return Path(str(files("hybridloc_cli") / "configs"))
