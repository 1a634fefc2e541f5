"""numpy's OpenBLAS on one thread, for code that steps simulators.

The simulators' numpy work is tiny linear algebra: the scripted expert's 6 x 6 damped least-squares solve per
arm and control step, a policy MLP's matmuls in locomotion datagen. OpenBLAS splits even these over its
threads, which then wait for cores the simulators (and, in evaluation and datagen, the other workers) hold.
Measured on the 2-core Intel Xeon: one 6 x 6 ``np.linalg.solve`` takes 4.4 us on one thread against 21 us on
two on an idle machine, and ~1.9 ms with both cores busy; a 256-wide MLP forward 0.13 ms against 1.9 ms.
"""

from __future__ import annotations

import contextlib
import ctypes


_API = []  # the (get, set) pair once found: the library stays loaded, so the lookup is made once per process


def openblas_threads_api():
    """(get, set) of the OpenBLAS that numpy loaded in this process, or None (not Linux, other BLAS)."""
    if not _API:
        api = _find_openblas_threads_api()
        if api is None:
            return None  # looked up again next time: numpy may load it later
        _API.append(api)
    return _API[0]


def _find_openblas_threads_api():
    try:
        with open("/proc/self/maps") as f:
            libs = {line.split()[-1] for line in f if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    except OSError:
        return None
    for path in sorted(libs):
        lib = ctypes.CDLL(path)  # already loaded: this only returns its handle
        for suffix in ("64_", ""):
            get, set_ = (getattr(lib, f"openblas_{n}_num_threads{suffix}", None) for n in ("get", "set"))
            if get is not None and set_ is not None:
                return get, set_
    return None


@contextlib.contextmanager
def single_threaded_blas():
    """Run the block with numpy's OpenBLAS on one thread, then restore its thread count."""
    api = openblas_threads_api()
    if api is None:
        yield
        return
    get, set_ = api
    before = get()
    set_(1)
    try:
        yield
    finally:
        set_(before)
