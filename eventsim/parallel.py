"""Running one task per sequence on a pool of worker processes, with a progress bar.

Workers are started with ``spawn``: a process forked after creating a GL context hangs
(docs/PERFORMANCE.md). Each worker sets up GL for itself. Results come back in completion order,
but each task's output depends on its arguments alone, so the worker count never changes bytes.
"""

import multiprocessing as mp
import queue
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from tqdm import tqdm

__all__ = ["run_tasks", "Progress"]

_progress_queue: Any = None


class Progress:
    """Progress reporting handed to a task: ``progress(n)`` adds n units (frames) to the bar."""

    def __init__(self, sink: Callable[[int], None]):
        self._sink = sink

    def __call__(self, n: int = 1) -> None:
        self._sink(n)


def _init_worker(q: Any) -> None:
    global _progress_queue
    _progress_queue = q
    from eventsim.gl import configure_gl

    configure_gl()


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
) -> Iterator[tuple[dict[str, Any], Any]]:
    """Run ``fn(progress=..., **kwargs)`` for each kwargs dict in ``tasks``; yield (kwargs, result).

    ``fn`` must be a module-level function (it is pickled to the workers). With ``workers == 1``
    the tasks run in this process, in order. An exception in a task propagates after the pool
    has been shut down, so the caller sees the first failure.
    """
    tasks = list(tasks)
    with tqdm(total=total_units, desc=desc, unit=unit, dynamic_ncols=True, smoothing=0.05) as bar:
        if workers <= 1:
            progress = Progress(bar.update)
            for kwargs in tasks:
                yield kwargs, fn(progress=progress, **kwargs)
            return
        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager:
            q = manager.Queue()
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(q,)) as pool:
                pending: dict[Future, dict[str, Any]] = {pool.submit(_call, fn, kw): kw for kw in tasks}
                try:
                    while pending:
                        done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                        _drain(q, bar)
                        for fut in done:
                            kwargs = pending.pop(fut)
                            yield kwargs, fut.result()
                    _drain(q, bar)
                except BaseException:
                    for fut in pending:
                        fut.cancel()
                    raise


def _drain(q: Any, bar: tqdm) -> None:
    while True:
        try:
            bar.update(q.get_nowait())
        except queue.Empty:
            return
