"""Monte Carlo and gain sweeps of the experiment (docs/sweeps.md): spec (the file, its checks and
the points), point (one point on a worker), engine (Dask, the journal, resume), stats (runs.csv,
summary.json, figures), bench. ``maglev.sweep(...)`` (maglev.api) runs one from Python."""
