"""The ``dask.distributed`` client of every many-task job: sweeps, SBC and refits.

A design sweep (:mod:`evertcal.calib.sweep`), the replications of simulation-based
calibration (:mod:`evertcal.calib.sbc`) and the refits of grouped cross-validation
(:mod:`evertcal.calib.crossval`) are many independent tasks. They run on one kind of
client (:func:`make_client`): a ``LocalCluster`` of single-threaded worker processes,
or a running scheduler given by its address. :func:`connect` decides between that and
running in this process, and :func:`map_indexed` runs one task per item and returns the
results in item order, whatever order they finish in.

Worker processes are spawned (``distributed.worker.multiprocessing-method`` is
``"spawn"`` by default), never forked from this multi-threaded process; each imports
PyMC and compiles its own models, and runs one task at a time (``threads_per_worker=1``).

A fit keeps numba's default thread count (``NUMBA_NUM_THREADS``, the cores of its
machine) in a worker, as it has in this process: a task changes nothing about how a
fit runs, only where. Same seed, same code, same data and the same compiled graphs
give bitwise-equal draws here, in this process or in a worker (the tests check it);
workers on other machines are only promised the same results to floating-point
rounding, which a sampler's trajectories can amplify. A sweep's tasks set one numba
thread themselves.
"""

from __future__ import annotations

import contextlib
import os
import sys
import uuid

__all__ = ["close_client", "connect", "make_client", "map_indexed", "run_tasks"]


def _check_workers(workers) -> None:
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")


def make_client(scheduler: str | None = None, workers: int | None = None, *, processes=True):
    """A ``dask.distributed`` client: on a remote scheduler, or on a new local cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"``; it is passed to
        ``distributed.Client`` as given. ``None`` starts a ``LocalCluster``.
    workers : int, optional
        Local cluster only: number of single-threaded workers (default: one per CPU).
    processes : bool
        Local cluster only: workers in processes (default) or threads of this process.

    Returns
    -------
    distributed.Client
        Close it with :func:`close_client`, which also closes a local cluster it started.

    Raises
    ------
    ValueError
        If ``workers`` is not a positive integer, or is given with a ``scheduler``.
    """
    import distributed

    _check_workers(workers)
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ValueError(
                f"scheduler must be an address such as tcp://host:8786, got {scheduler!r}"
            )
        if workers is not None:
            raise ValueError(
                f"workers={workers!r} applies to a local cluster only; a remote scheduler "
                f"({scheduler}) has the workers it has"
            )
        return distributed.Client(scheduler)
    cluster = distributed.LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=processes,
        dashboard_address=":0",  # any free port: two clusters on one machine must not clash
    )
    client = distributed.Client(cluster)
    client._sweep_cluster = cluster  # closed with the client by close_client
    return client


def close_client(client) -> None:
    """Close a client and the local cluster it started.

    Every result has been collected by then, so a worker process that is slow to exit
    (its interpreter's teardown on busy cores) is killed without the nanny's warning.
    """
    import logging

    cluster = getattr(client, "_sweep_cluster", None)
    client.close()
    if cluster is not None:
        nanny = logging.getLogger("distributed.nanny")
        level = nanny.level
        nanny.setLevel(logging.ERROR)
        try:
            cluster.close()
        finally:
            nanny.setLevel(level)


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None, client=None):
    """The client a many-fit job runs on, or None to run in this process.

    ``client`` given: that one (left open). ``scheduler`` given: a client of it.
    ``workers`` of 2 or more: a new local cluster of that many single-threaded worker
    processes. Otherwise (``workers`` None or 1, no scheduler) None: the caller runs its
    tasks one after the other here, as it always has. A client made here is closed on
    exit (:func:`close_client`).
    """
    _check_workers(workers)
    if client is not None:
        if scheduler is not None or workers is not None:
            raise ValueError("give a client, or a scheduler / workers to make one, not both")
        yield client
        return
    if scheduler is None and (workers is None or workers == 1):
        yield None
        return
    made = make_client(scheduler, workers)
    try:
        yield made
    finally:
        close_client(made)


def _limit_compiled_threads() -> None:
    """One core per dask thread: the compiled forward kernels would otherwise use them all."""
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.set_num_threads(1)  # thread-local in numba's threading layers


def _call(fn, args: tuple, kwargs: dict):
    """The task run on a worker: ``fn(*args, **kwargs)``."""
    return fn(*args, **kwargs)


def map_indexed(client, fn, items, *, name: str = "task", progress=None, **kwargs) -> list:
    """``[fn(*item, **kwargs) for item in items]`` with one task per item on ``client``.

    Every task is submitted at once; the scheduler runs them as workers free up. The
    results are returned in the order of ``items``, whatever order the tasks finish in;
    ``progress(index, result, done, total)`` is called as each one finishes. A task's
    error is raised here, and the tasks still pending are cancelled.
    """
    import distributed

    items = [tuple(item) for item in items]
    token = uuid.uuid4().hex[:12]  # unique keys: runs sharing a scheduler do not collide
    futures = [
        client.submit(_call, fn, item, kwargs, key=f"{name}-{i}-{token}", pure=False)
        for i, item in enumerate(items)
    ]
    index = {f.key: i for i, f in enumerate(futures)}
    results: list = [None] * len(items)
    done = 0
    try:
        for future in distributed.as_completed(futures):
            i = index[future.key]
            results[i] = future.result()  # a task's error is raised here
            future.release()
            done += 1
            if progress is not None:
                progress(i, results[i], done, len(items))
    except BaseException:
        client.cancel(futures)
        raise
    return results


def run_tasks(
    fn, items, *, scheduler=None, workers=None, client=None, name="task", progress=None
) -> list:
    """``[fn(*item) for item in items]``: here one after the other, or one task each on dask.

    Where they run is :func:`connect`'s choice (``client``, ``scheduler``, ``workers``);
    in this process with none of them. The results come back in the order of ``items``
    either way, and ``progress(index, result, done, total)`` is called as each finishes.
    """
    items = [tuple(item) for item in items]
    with connect(scheduler, workers, client) as dask_client:
        if dask_client is not None:
            return map_indexed(dask_client, fn, items, name=name, progress=progress)
        results = []
        for i, item in enumerate(items):
            results.append(fn(*item))
            if progress is not None:
                progress(i, results[-1], i + 1, len(items))
        return results
