"""The ground: storage (io, hdf5), the job pool (jobs), paths, task names, seeds and the multi-agent dataset
view. It imports no family, baselines or CLI; everything else may import it."""
