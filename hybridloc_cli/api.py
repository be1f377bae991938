"""The Python API of DESIGN §3: a results directory of ``hybridloc run`` as pandas / geopandas tables.

.. code-block:: python

    import hybridloc_cli as hl
    df  = hl.load_results(DIR)   # one row per method × frame
    m   = hl.evaluate(DIR)       # {method: {metric: value}}, the numbers of `hybridloc eval DIR --format json`
    gdf = hl.load_sets(DIR)      # the feasible sets as a GeoDataFrame in the run's CRS

All three read the files through the evaluation code of ``hybridloc eval``
(:func:`hybridloc_cli.evaluation.metrics.load_results` validates them,
:func:`~hybridloc_cli.evaluation.metrics.compute_metrics` scores them), so they see the same frames, the same
errors and the same numbers as the command line; nothing here recomputes a metric. They write nothing
(``eval`` also writes ``metrics.json``, ``report.md`` and plots). Bad input raises
:class:`hybridloc_cli.errors.ResultsError` with the message ``eval`` would print.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import ResultsError

if TYPE_CHECKING:  # pragma: no cover - only for the annotations
    import geopandas
    import pandas

__all__ = ["evaluate", "load_results", "load_sets"]

#: ``run.json["crs"]`` of runs in a local, non-georeferenced frame (indoor maps, laser logs)
LOCAL_CRS = "local"


def _metrics(results_dir):
    from .evaluation.metrics import evaluate as _evaluate

    return _evaluate(Path(results_dir))


def evaluate(results_dir: str | Path) -> dict[str, dict[str, Any]]:
    """DESIGN §5's metrics of every method in a results directory.

    Parameters
    ----------
    results_dir
        The ``--out`` directory of ``hybridloc run`` (``run.json`` and ``<method>/estimates.csv``).

    Returns
    -------
    dict
        ``{method: {metric: value}}`` in the papers' method order, exactly the ``"methods"`` object of
        ``hybridloc eval DIR --format json`` (lengths m, angles deg, times s, percentages %; ``None`` where a
        metric does not apply; stage times as ``runtime_<stage>_s``).
    """
    return _metrics(results_dir).to_dict()["methods"]


def load_results(results_dir: str | Path) -> pandas.DataFrame:
    """Every method's estimates in one table.

    Returns
    -------
    pandas.DataFrame
        One row per method × frame (methods in the papers' order, frames ascending; a frame written twice
        by a resumed run keeps its last row, as in ``eval``): ``method``, then the ``estimates.csv`` columns
        (DESIGN §3; numbers as float, ``frame`` as int, empty cells NaN, ``t_<stage>_s`` NaN for methods
        without that stage), then

        - ``error_m``: the 2D translation error ‖estimate − truth‖ (m),
        - ``yaw_error_deg``: the absolute yaw error, wrapped to [0°, 180°],

        both NaN where the frame has no ground truth or no estimate. They are the per-frame errors behind
        ``eval``'s ``rmse_translation_m`` / ``mean_orientation_error_deg`` (for a method with ground truth,
        ``sqrt(mean(error_m²))`` over its rows is its RMSE).
    """
    import numpy as np
    import pandas as pd

    metrics = _metrics(results_dir)
    frames = []
    for name, t in metrics.per_frame.items():
        table = t[_estimate_columns(t)].copy()
        judged = (t["has_truth"] & t["has_estimate"]).to_numpy()
        table["error_m"] = np.where(judged, t["err_t_m"].to_numpy(float), np.nan)
        table["yaw_error_deg"] = np.where(judged, np.rad2deg(np.abs(t["err_yaw_rad"].to_numpy(float))), np.nan)
        table.insert(0, "method", name)
        frames.append(table)
    return pd.concat(frames, ignore_index=True, sort=False)


#: per-frame columns ``compute_metrics`` adds to an estimates table (not part of the file)
_DERIVED = frozenset({
    "geometry", "has_truth", "scored", "has_estimate", "has_set", "err_x_m", "err_y_m", "err_t_m", "err_yaw_rad",
    "contains", "small_radius_m", "large_radius_m", "theta_radius_rad", "protection_radius_m", "outside_feasible",
})


def _estimate_columns(t) -> list[str]:
    """The estimates.csv columns of a per-frame table, in DESIGN §3's order, extras after."""
    from .results import BASE_COLUMNS, TRUTH_COLUMNS

    fixed = [*BASE_COLUMNS, *TRUTH_COLUMNS, "message"]
    rest = [c for c in t.columns if c not in _DERIVED and c not in fixed]
    stages = [c for c in rest if c.startswith("t_") and c.endswith("_s")]
    return [*fixed, *stages, *(c for c in rest if c not in stages)]


def load_sets(results_dir: str | Path) -> geopandas.GeoDataFrame:
    """The feasible position sets of every method that writes them (``hybrid``, ``prior``, …).

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``method``, ``frame``, ``geometry`` (the ``polygon_wkt`` polygons, shapely Polygon /
        MultiPolygon in the map frame), one row per frame with a non-empty set; ``crs`` = ``run.json["crs"]``
        (None for a run in a local frame, ``"local"``).

    Raises
    ------
    ResultsError
        As :func:`evaluate`, or when ``run.json["crs"]`` is not a CRS pyproj understands.
    """
    import geopandas as gpd
    import pandas as pd
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    metrics = _metrics(results_dir)
    crs = metrics.run.crs
    if crs in (None, "", LOCAL_CRS):
        crs = None
    else:
        try:
            crs = CRS.from_user_input(crs)
        except CRSError as exc:
            raise ResultsError(f"{Path(results_dir) / 'run.json'}: crs {metrics.run.crs!r} is not a CRS "
                               f"pyproj understands ({exc})") from None
    parts = []
    for name, t in metrics.per_frame.items():
        has = t["has_set"].to_numpy()
        parts.append(pd.DataFrame({"method": name, "frame": t["frame"].to_numpy()[has],
                                   "geometry": t["geometry"].to_numpy(object)[has]}))
    table = pd.concat(parts, ignore_index=True)
    return gpd.GeoDataFrame(table, geometry="geometry", crs=crs)
