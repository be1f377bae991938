"""Running methods over datasets and evaluating their results: runner, metrics, tables, plots, reports."""
