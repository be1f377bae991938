"""hybridloc: localization in building maps, evaluated frame by frame.

Guaranteed interval pose sets (line selection → interval Hough → orientation contraction → minimal
position polygon), bounded Levenberg–Marquardt inside them, and the probabilistic baselines (MCL, feature
EKF, AMCL, IAMCL), all on the same data, with tables that mirror the papers.

Python API (DESIGN §3, :mod:`hybridloc_cli.api`; imported on first use, so ``import hybridloc_cli`` stays
light)::

    import hybridloc_cli as hl
    df  = hl.load_results(DIR)   # pandas DataFrame, one row per method × frame
    m   = hl.evaluate(DIR)       # {method: {metric: value}}, as `hybridloc eval DIR --format json`
    gdf = hl.load_sets(DIR)      # geopandas GeoDataFrame of the feasible sets, crs = run.json crs
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hybridloc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "evaluate", "load_results", "load_sets"]

_API = frozenset({"evaluate", "load_results", "load_sets"})


def __getattr__(name: str):
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
