"""Running one task per sequence on a pool of worker processes, with a progress bar.

Workers are started with ``spawn``: a process forked after creating a GL context hangs
(docs/PERFORMANCE.md). Each worker sets up GL for itself. Results come back in completion order,
but each task's output depends on its arguments alone, so the worker count never changes bytes.

With ``ray_address`` the same task function runs as a Ray task on a cluster instead
(docs/SCALING.md): only the executor differs. Ray is an optional dependency (``pip install
eventsim[ray]``); it is imported only then.
"""

import logging
import multiprocessing as mp
import queue
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from functools import partial
from typing import Any

from tqdm import tqdm

__all__ = ["run_tasks", "Progress"]

log = logging.getLogger(__name__)

_progress_queue: Any = None


class Progress:
    """Progress reporting handed to a task: ``progress(n)`` adds n units (frames) to the bar."""

    def __init__(self, sink: Callable[[int], None]):
        self._sink = sink

    def __call__(self, n: int = 1) -> None:
        self._sink(n)


def _init_worker(q: Any) -> None:
    # No GL set-up here: tasks that render choose GL where they import mujoco
    # (eventsim/render/sequence.py), and converting needs none.
    global _progress_queue
    _progress_queue = q


def _call(fn: Callable[..., Any], kwargs: dict[str, Any]) -> Any:
    return fn(progress=Progress(_progress_queue.put), **kwargs)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Iterable[dict[str, Any]],
    *,
    workers: int,
    total_units: int,
    desc: str,
    unit: str = "frame",
    ray_address: str | None = None,
    max_retries: int = 3,
    show_progress: bool = True,
    catch: tuple[type[Exception], ...] = (),
) -> Iterator[tuple[dict[str, Any], Any]]:
    """Run ``fn(progress=..., **kwargs)`` for each kwargs dict in ``tasks``; yield (kwargs, result).

    ``fn`` must be a module-level function (it is pickled to the workers). With ``workers == 1``
    the tasks run in this process, in order. A task that raises one of ``catch`` (a broken
    sequence) does not stop the others: it is yielded as (kwargs, the exception). Any other
    exception propagates after the pool has been shut down, so the caller sees the first failure.
    A worker process that dies outright costs its pool's unfinished tasks a rerun in a new pool, up
    to ``max_retries`` times each; then ``BrokenProcessPool`` propagates.

    With ``ray_address`` (``"auto"``, ``"HOST:PORT"`` of a head, ``"ray://HOST:10001"``, or
    ``"local"`` for a private single-machine cluster) each task is a Ray task of one CPU, retried
    up to ``max_retries`` times when it fails or its worker dies; ``workers`` is then ignored (the
    cluster's CPUs decide). ``show_progress=False`` hides the bar (the tasks still report to it).
    """
    tasks = list(tasks)
    workers = min(workers, len(tasks))
    with tqdm(total=total_units, desc=desc, unit=unit, dynamic_ncols=True, smoothing=0.05, disable=not show_progress) as bar:
        if ray_address is not None:
            yield from _run_ray(fn, tasks, address=ray_address, bar=bar, max_retries=max_retries, catch=catch)
            return
        if workers <= 1:
            progress = Progress(bar.update)
            for kwargs in tasks:
                yield kwargs, _outcome(partial(fn, progress=progress, **kwargs), catch)
            return
        yield from _run_pool(fn, tasks, workers=workers, bar=bar, max_retries=max_retries, catch=catch)


def _run_pool(fn: Callable[..., Any], tasks: list[dict[str, Any]], *, workers: int, bar: tqdm, max_retries: int,
              catch: tuple[type[Exception], ...]) -> Iterator[tuple[dict[str, Any], Any]]:
    """The tasks on spawned worker processes. A worker that dies without a Python exception (a crash
    in a C library, the OOM killer) breaks the whole pool: its unfinished tasks then run again in a
    new pool, each up to ``max_retries`` times, as Ray retries them (a task's output depends on its
    arguments alone and is renamed into place only when complete, so a rerun is safe)."""
    ctx = mp.get_context("spawn")
    broken = [0] * len(tasks)  # pools that broke under each task
    todo = list(range(len(tasks)))
    with ctx.Manager() as manager:
        q = manager.Queue()
        while todo:
            died: list[int] = []
            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx, initializer=_init_worker,
                                     initargs=(q,)) as pool:
                pending: dict[Future, int] = {pool.submit(_call, fn, tasks[i]): i for i in todo}
                try:
                    while pending:
                        done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                        _drain(q, bar)
                        for fut in done:
                            i = pending.pop(fut)
                            try:
                                outcome = _outcome(fut.result, catch)
                            except BrokenProcessPool:
                                broken[i] += 1
                                if broken[i] > max_retries:
                                    raise
                                died.append(i)
                                continue
                            yield tasks[i], outcome
                    _drain(q, bar)
                except BaseException:
                    for fut in pending:
                        fut.cancel()
                    raise
            if died:
                log.warning("a worker process died (no Python error: a crash in a library, or out of memory); "
                            "running its pool's %d unfinished task(s) again", len(died))
            todo = sorted(died)


def _outcome(result: Callable[[], Any], catch: tuple[type[Exception], ...]) -> Any:
    """``result()``, or the exception it raised when that is one of ``catch``."""
    try:
        return result()
    except catch as exc:
        return exc


def _drain(q: Any, bar: tqdm) -> None:
    while True:
        try:
            bar.update(q.get_nowait())
        except queue.Empty:
            return


# --- Ray: the same task function on a cluster


def _ray_call(module: str, name: str, kwargs: dict[str, Any]) -> tuple[Any, int]:
    """Runs in a Ray worker: GL set up as in a pool worker; returns the result and the units done.

    The task function comes by name and is imported only after ``configure_gl``: importing it
    may import mujoco, which reads ``MUJOCO_GL`` once, at import.
    """
    import importlib

    from eventsim.gl import configure_gl

    configure_gl()
    fn = getattr(importlib.import_module(module), name)
    done = [0]

    def sink(n: int) -> None:
        done[0] += n

    return fn(progress=Progress(sink), **kwargs), done[0]


def _ray_env() -> dict[str, str]:
    """Environment of the Ray workers: one llvmpipe thread each; the driver's GL platform if it set one."""
    import os

    from eventsim.errors import GLUnavailableError
    from eventsim.gl import configure_gl

    platform = os.environ.get("MUJOCO_GL")
    if not platform:
        try:
            platform = configure_gl()
        except GLUnavailableError:  # a driver without GL: the nodes most likely have EGL
            platform = "egl"
    return {"LP_NUM_THREADS": "1", "MUJOCO_GL": platform}


def _run_ray(fn: Callable[..., Any], tasks: list[dict[str, Any]], *, address: str, bar: tqdm, max_retries: int,
             catch: tuple[type[Exception], ...]) -> Iterator[tuple[dict[str, Any], Any]]:
    """Submit every task to the Ray cluster at ``address``; yield (kwargs, result) as they finish.

    Progress advances by a task's units when it finishes (Ray workers cannot reach the bar).
    Output files are written by the tasks themselves, so the dataset folder must be the same
    path on every node (a shared file system). A task's exception is yielded when it is one of
    ``catch``, else re-raised as the task's own exception type after the remaining tasks are cancelled.
    """
    import logging

    from eventsim.errors import ConfigError

    try:
        import ray
    except ImportError:
        raise ConfigError("--ray-address needs Ray: pip install 'eventsim[ray]' (or ray[default]==2.60.0)") from None
    log = logging.getLogger(__name__)
    started_here = not ray.is_initialized()
    if started_here:
        init_args: dict[str, Any] = {"runtime_env": {"env_vars": _ray_env()}, "log_to_driver": False}
        if address == "local":
            init_args.update(address="local", include_dashboard=False)
        else:
            init_args["address"] = address
        try:
            ray.init(**init_args)
        except ConnectionError as exc:
            raise ConfigError(f"--ray-address {address}: no Ray cluster there ({exc}); start one with `ray start --head`") from None
    log.info("Ray cluster %s: %s CPUs", address, ray.cluster_resources().get("CPU"))
    remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(_ray_call)
    pending = {remote.remote(fn.__module__, fn.__qualname__, kw): kw for kw in tasks}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in done:
                kwargs = pending.pop(ref)
                try:
                    result, units = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, catch):
                        yield kwargs, cause
                        continue
                    raise (cause if isinstance(cause, Exception) else exc) from None
                bar.update(units)
                yield kwargs, result
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
