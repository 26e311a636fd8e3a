"""Parameter studies: many lockstep runs over a grid of scenario parameters, into one results table.

    spec       the sweep spec as typed frozen dataclasses (axes, zips, samples, repeats)
    load       the sweep file (TOML) into a spec, checked whole
    expand     the spec's points, each resolved to a Scenario with a stable run id
    worker     one run in a worker process: simulate() and its outcome
    executors  a local process pool or a Dask distributed cluster
    table      the Parquet results table, written row by row, compacted at the end
    keep       which runs keep their time series
    progress   bar with rate and ETA (plain lines when not on a terminal)
    runner     plan, estimate, execute, write; resume
    plot       heat map over two axes (SMC on / off side by side) and median-and-band over one
    studies    the built-in sweep files

``teleop sweep`` (common/lab/commands/sweep.py) is the command line; docs/sweeps.md the user's guide.
"""
