"""the ground: storage, paths, task names, seeds, dataset view, job pool — imports no family, baselines or CLI"""
