"""``mavlift sweep``: many missions or simulations over axes of values, run on Dask distributed (issue 21).

``spec``: the sweep file (base config, target, axes, mode) read into frozen values, expanded into runs with
stable ids. ``toml``: the materialised run configs (a base config with the run's values set). ``runner``: one run
(a ``mavlift mission run`` subprocess in its own process group, or an offline chunk) and its metrics.
``store``: the SQLite results store (one row per run, one transaction each). ``engine``: the runs on a Dask
cluster (a LocalCluster by default). ``report``: the per-axis table. ``cli``: the command. ``plots``: the
figures of ``mavlift plot SWEEP_DIR``. docs/sweep.md tells how to use it, on one machine or many.
"""
