"""`mango sweep`: a benchmark grid (a TOML spec) run as Ray tasks, one run folder per cell, resumable.

  * ``spec``: the TOML file -> its cells (coordinates, the settings each is trained and evaluated with, the
    folder name), and the comparison of a cell with the one already in its folder;
  * ``cell``: what a Ray task does for one cell (train or resume, then `eval/run_goals.py`), and the cell's
    state as its folder records it;
  * ``progress``: the live table of cells, read from each cell's status file and metrics.csv;
  * ``driver``: Ray (local or a cluster), the scheduling loop and ``sweep.json``, which `mango report` reads.

Only ``driver`` imports Ray, inside its functions: specs, dry runs and reports work without it.
"""
