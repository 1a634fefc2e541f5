"""The ground: storage (io, hdf5), the job pool (jobs), paths, task names, seeds (named streams), process setup
(offscreen GL, quiet third-party logs, SIGTERM as Ctrl-C), provenance (the code version) and the multi-agent
dataset view. It imports no family, baselines or CLI; everything else may import it."""
