"""Sweeps and Monte Carlo: many seeded runs of one scenario over a grid of overrides, on Dask.

spec.py (the sweep file), cases.py (grid x seeds -> cases and their ids), worker.py (one case on a
Dask worker), tables.py (runs.csv, summary.csv), figures.py (heat maps), runner.py (the client).
"""
