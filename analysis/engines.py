"""Where the analysis runs its strides: in batches, and on a cluster.

Batches. :func:`batch_strides` runs N strides in one call: the model's compiled
``stride_batch`` when it has the ability (:class:`~slip_envs.models.base.HasStrideBatch`),
else a plain loop over ``stride`` (:func:`loop_strides`) with the same result type, so
every analysis routine has one code path for both kinds of model. Each row of a model's
``stride_batch`` is bit-identical to ``stride`` on the same inputs, so the analysis gives
identical results either way (the tests run both).

Threads. A model's ``stride_batch`` may spread a large batch over numba's threads. Where
the analysis itself runs tasks in parallel (worker processes, Dask workers, a thread
pool), each task keeps to one numba thread (:func:`numba_threads`), or the two levels of
parallelism would fight for the same cores.

Engines. Sweeps split their work into chunks and hand them to a
``concurrent.futures.Executor``: a ``ProcessPoolExecutor`` by default, or Dask
(:func:`dask_executor`): ``engine="dask"`` starts a ``distributed.LocalCluster`` (or
connects to a running scheduler at ``address``) and uses ``Client.get_executor()``, the
executor of the ``distributed`` package that follows the ``concurrent.futures`` API.
That needs the ``[cluster]`` extra; without it ``engine="dask"`` raises a one-line
ImportError naming the extra.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import sys
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any, Iterator

import numpy as np

from slip_envs._extras import require
from slip_envs.models.base import FAILURE_CODES, HasStrideBatch, Model, StrideBatch

#: failure name -> integer code of :class:`StrideBatch` (0 = success)
CODE_OF: dict[str | None, int] = {name: code for code, name in FAILURE_CODES.items()}
ENGINES = ("process", "dask")  #: the engines of :func:`open_executor`
DASK_THREADS_PER_WORKER = 1  #: threads per Dask worker process of a local cluster
#: smallest batch that may use numba's threads (batch_strides); smaller ones use one
PARALLEL_MIN_ROWS = 4096
#: modules the fork server of the worker processes imports once (process_context)
PRELOAD = ("slip_envs.analysis.sweeps", "slip_envs.models")
#: numba threading layers after which a fork is safe (None: no layer started yet)
FORK_SAFE_LAYERS = (None, "tbb", "workqueue")

_BATCH_CACHE: dict[type, bool] = {}


def has_batch(model: Model) -> bool:
    """``isinstance(model, HasStrideBatch)``, remembered per model class (a runtime
    protocol check costs about as much as a stride)."""
    hit = _BATCH_CACHE.get(type(model))
    if hit is None:
        hit = _BATCH_CACHE[type(model)] = isinstance(model, HasStrideBatch)
    return hit


def loop_strides(model: Model, states: np.ndarray, actions: np.ndarray,
                 grounds: np.ndarray | None = None) -> StrideBatch:
    """N strides by a loop over ``model.stride``, as a :class:`StrideBatch` (no ``info``).

    The fallback of :func:`batch_strides` for models without ``stride_batch``. A bad row
    raises the model's ValueError, as ``stride`` does.
    """
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    n = len(states)
    out = np.full(states.shape, np.nan)
    code = np.zeros(n, dtype=np.int64)
    t_stance = np.full(n, np.nan)
    t_flight = np.full(n, np.nan)
    for i in range(n):
        if grounds is None:
            s = model.stride(states[i], actions[i])
        else:
            s = model.stride(states[i], actions[i], ground=float(grounds[i]))
        if s.failure is None:
            out[i] = s.state
        else:
            code[i] = CODE_OF[s.failure]
        t_stance[i] = s.t_stance
        t_flight[i] = s.t_flight
    return StrideBatch(out, code, t_stance, t_flight, {})


def batch_strides(model: Model, states: Any, actions: Any, grounds: Any = None
                  ) -> StrideBatch:
    """N strides: ``model.stride_batch`` if the model has it, else :func:`loop_strides`.

    Batches under ``PARALLEL_MIN_ROWS`` rows run on one numba thread: starting the
    threads costs more than they save there (and far more on a busy machine).

    Args:
        states: (N, n) section states (SI units, ``model.state_names``).
        actions: (N, m) actions.
        grounds: (N,) heights of the next ground relative to the last [m], or None (flat).
    """
    S = np.ascontiguousarray(states, dtype=np.float64)
    A = np.ascontiguousarray(actions, dtype=np.float64)
    if S.ndim == 1:
        S = S.reshape(1, -1)
    if A.ndim == 1:
        A = A.reshape(len(S), -1)
    G = None if grounds is None else np.ascontiguousarray(grounds, dtype=np.float64)
    if has_batch(model):
        if len(S) < PARALLEL_MIN_ROWS:
            with numba_threads(1):
                return model.stride_batch(S, A, G)
        return model.stride_batch(S, A, G)
    return loop_strides(model, S, A, G)


@contextlib.contextmanager
def numba_threads(n: int | None) -> Iterator[None]:
    """Run the block with numba's thread count (of this thread) set to ``n``
    (None: unchanged). Used by parallel tasks so that ``stride_batch`` stays on one
    thread inside each task."""
    if n is None:
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(before)


# --- engines -------------------------------------------------------------------------------
def require_dask(what: str = 'engine="dask"') -> None:
    """ImportError (one line, naming the ``[cluster]`` extra) unless Dask's
    ``distributed`` imports."""
    require("cluster", "distributed", "dask", what=what)


@contextlib.contextmanager
def dask_executor(address: str | None = None, workers: int = 2, *,
                  processes: bool = True, threads_per_worker: int = DASK_THREADS_PER_WORKER
                  ) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor on Dask: ``distributed.Client(...).get_executor()``.

    Args:
        address: a running scheduler ("tcp://host:8786"); None starts a
            ``distributed.LocalCluster`` of ``workers`` workers here and stops it on exit.
        workers: workers of the local cluster (ignored with ``address``).
        processes: local workers as processes (True) or threads of this process.
        threads_per_worker: threads of each local worker.

    The client (and the local cluster) are closed when the block ends. Needs the
    ``[cluster]`` extra.
    """
    require_dask()
    from distributed import Client, LocalCluster

    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=threads_per_worker,
                               processes=processes, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(address)
    try:
        ex = client.get_executor()
        try:
            yield ex
        finally:
            ex.shutdown(wait=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def check_engine(engine: str | None, address: str | None) -> str | None:
    """Validate ``engine`` (None, "process" or "dask") and ``address`` (only with Dask)."""
    if engine is not None and engine not in ENGINES:
        raise ValueError(f"engine must be one of {list(ENGINES)} or None, got {engine!r}")
    if address is not None:
        if engine != "dask":
            raise ValueError('address (a Dask scheduler) needs engine="dask"')
        if not isinstance(address, str) or not address:
            raise ValueError(f"address must be a scheduler address string, got {address!r}")
    if engine == "dask":
        require_dask()
    return engine


def numba_threading_layer() -> str | None:
    """The threading layer numba has started in this process ("omp", "tbb",
    "workqueue"), or None if no parallel numba code has run here yet."""
    numba = sys.modules.get("numba")
    if numba is None:
        return None
    try:
        return str(numba.threading_layer())
    except ValueError:  # not started
        return None


def process_context() -> multiprocessing.context.BaseContext:
    """The start method of the worker processes.

    A plain fork (quick, and scripts need no ``if __name__ == "__main__"`` guard) while
    numba's threads have not run in this process; once they have, and the layer is GNU
    OpenMP, a forked child dies (OpenMP does not survive a fork), so the workers come
    from a fork server ("forkserver", which starts clean and preloads the analysis
    package; "spawn" where there is none). Scripts then need the main-module guard, as
    on every platform without fork."""
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and numba_threading_layer() in FORK_SAFE_LAYERS:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(list(PRELOAD))
        return ctx
    return multiprocessing.get_context("spawn")


@contextlib.contextmanager
def open_executor(engine: str | None, workers: int, address: str | None = None
                  ) -> Iterator[Executor]:
    """An executor for ``engine``: "process" (or None) a ``ProcessPoolExecutor`` of
    ``workers`` processes, "dask" :func:`dask_executor`; shut down on exit."""
    check_engine(engine, address)
    if engine == "dask":
        with dask_executor(address, workers) as ex:
            yield ex
        return
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=process_context())
    try:
        yield ex
    finally:
        ex.shutdown()
