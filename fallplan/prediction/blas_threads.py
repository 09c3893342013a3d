"""Run a block of LAPACK calls on one OpenBLAS thread.

An exact-GP fit is a loop of medium-size Cholesky factorisations and inversions separated by
numpy work; there, waking OpenBLAS's worker threads for every call costs more than they save
(on a 2-core machine the factorisations ran 4x slower in the loop than back to back). numpy and
scipy each ship their own OpenBLAS, so the thread count is set in every OpenBLAS the process
has loaded, then restored. Where none is found (another BLAS, another OS) this does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes

_PREFIXES = ("openblas", "scipy_openblas")
_SUFFIXES = ("", "64_")


def _loaded_openblas():
    """(get, set) function pairs of every OpenBLAS loaded in this process (Linux only)."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower() and ".so" in line}
    except OSError:
        return []
    pairs = []
    for path in sorted(paths):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in _PREFIXES:
            for suffix in _SUFFIXES:
                getter = getattr(library, f"{prefix}_get_num_threads{suffix}", None)
                setter = getattr(library, f"{prefix}_set_num_threads{suffix}", None)
                if getter is not None and setter is not None:
                    pairs.append((getter, setter))
    return pairs


_OPENBLAS = None


@contextlib.contextmanager
def single_threaded_blas():
    """Within the block, every loaded OpenBLAS uses one thread."""
    global _OPENBLAS
    if _OPENBLAS is None:
        _OPENBLAS = _loaded_openblas()
    previous = [getter() for getter, _ in _OPENBLAS]
    for _, setter in _OPENBLAS:
        setter(1)
    try:
        yield
    finally:
        for (_, setter), count in zip(_OPENBLAS, previous):
            setter(count)
