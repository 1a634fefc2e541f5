"""numpy's OpenBLAS on one thread where simulators step (mango_core.blas)."""

import numpy as np

from mango_core.blas import openblas_threads_api, single_threaded_blas


def test_single_threaded_blas_runs_its_block_on_one_thread_and_restores_the_count():
    np.linalg.solve(np.eye(3), np.ones(3))  # numpy's OpenBLAS is loaded
    api = openblas_threads_api()
    assert api is not None, "numpy's OpenBLAS not found in /proc/self/maps"
    get, set_ = api
    before = get()
    set_(2)
    try:
        with single_threaded_blas():
            assert get() == 1
            assert np.allclose(np.linalg.solve(2 * np.eye(6), np.ones(6)), 0.5)
        assert get() == 2
        try:
            with single_threaded_blas():
                raise KeyError("inside")
        except KeyError:
            pass
        assert get() == 2  # restored after an exception too
    finally:
        set_(before)
