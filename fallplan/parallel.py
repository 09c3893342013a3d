"""Where parallel work runs: in this process, on a local process pool, or on a Dask cluster.

Everything goes through :class:`concurrent.futures.Executor`; a Dask cluster is used through
``distributed.Client(address).get_executor()``. Tasks must be module-level functions of plain
data, so that they pickle; results never depend on which engine or how many workers ran them.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from concurrent.futures import Executor, Future, ProcessPoolExecutor

from fallplan.errors import ConfigError

#: Thread-pool sizes of numerical libraries, set to 1 in worker processes (inherited at spawn).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class InlineExecutor(Executor):
    """Runs each task at once in the calling process (``workers=1``)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:  # the caller sees it through future.result()
            future.set_exception(error)
        return future


@contextlib.contextmanager
def make_executor(workers: int = 1, scheduler: str | None = None):
    """An executor for ``workers`` local processes, or for the Dask scheduler at ``scheduler``.

    Parameters
    ----------
    workers : int
        1 runs in this process; more starts a process pool (spawned, so Drake is imported
        afresh in each worker).
    scheduler : str, optional
        Address of a Dask scheduler, e.g. ``tcp://10.0.0.5:8786``; needs ``fallplan[cluster]``.
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs dask.distributed: pip install 'fallplan[cluster]'") from None
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as error:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler!r}: {error}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        yield InlineExecutor()
        return
    for variable in THREAD_VARIABLES:  # one thread per worker: the workers are the parallelism
        os.environ.setdefault(variable, "1")
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool
