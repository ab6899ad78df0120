"""Parameter sweeps and Monte Carlo over scenarios: grid specs, runner (local / Dask), results, plots.

Modules: grid (parse --grid, validate every point), runner (plan, chunks, local and Dask
execution, Ctrl-C), results (table, summary, files), plots (heatmaps, distributions).
"""
