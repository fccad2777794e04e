"""Where per-input work runs: this machine's process pool, or a Ray cluster.

An :class:`Engine` maps a picklable module-level function over items and yields
``(index, result)`` as results arrive, in any order; callers put them back in input order,
so a dataset's bytes do not depend on the engine or the number of workers. Work that dies
with its process (a killed worker, an out-of-memory kill) is retried by the engine and
then comes back as a :class:`LostWork` instead of a result.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from visclab.processing.errors import ProcessingError

ENGINES = ("local", "ray")
RAY_RETRIES = 3
"""How many times Ray runs a task again after its worker process died."""


@dataclass(frozen=True)
class LostWork:
    """An item whose worker process died every time it was tried."""

    reason: str


def init_worker() -> None:
    # Lazy: `visclab --help` must not load cv2.
    import cv2

    cv2.setNumThreads(1)  # one process per core already


class Engine(ABC):
    """Runs functions over items; a context manager (``close`` frees its workers)."""

    name: str
    workers: int

    @abstractmethod
    def imap_unordered(
        self, fn: Callable[[Any], Any], items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(items[index]) or LostWork)`` for every item, as they finish."""

    def close(self) -> None:  # noqa: B027 (most engines hold nothing)
        """Free the engine's workers."""

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalEngine(Engine):
    """A spawn process pool on this machine (inline when one worker or one item)."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ProcessingError(f"--workers must be at least 1 (got {workers})")
        self.workers = workers

    def imap_unordered(
        self, fn: Callable[[Any], Any], items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        if self.workers == 1 or len(items) <= 1:
            for index, item in enumerate(items):
                yield index, fn(item)
            return
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(self.workers, mp_context=context, initializer=init_worker) as pool:
            futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
            try:
                for future in as_completed(futures):
                    try:
                        yield futures[future], future.result()
                    except BrokenProcessPool:
                        raise ProcessingError(
                            "a worker process died (killed, or out of memory); nothing was "
                            "written: run again, with fewer --workers if memory is short"
                        ) from None
            finally:
                for future in futures:
                    future.cancel()


def _call_in_ray_worker(fn: Callable[[Any], Any], item: Any) -> Any:
    init_worker()
    return fn(item)


class RayEngine(Engine):
    """Ray tasks on the cluster at ``address`` (``auto``, ``ray://host:port``), or on a
    Ray started here with ``workers`` CPUs when ``address`` is None.

    Ray is imported only here (it is slow to import and an optional extra). At most
    ``2 × the cluster's CPUs`` tasks are in flight, so results stream back while the
    rest wait, and the driver never holds more than that many results unread.
    """

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        if workers < 1:
            raise ProcessingError(f"--workers must be at least 1 (got {workers})")
        try:
            import ray
        except ImportError:
            raise ProcessingError(
                "--engine ray needs Ray: pip install 'visclab[cluster]'"
            ) from None
        self._ray = ray
        self._started_here = not ray.is_initialized()
        if self._started_here:
            options: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if address is None:
                options["num_cpus"] = workers
            try:
                ray.init(address=address, **options)
            except Exception as error:  # ConnectionError, a missing ray[client], a bad URL…
                where = f"the Ray cluster at {address}" if address else "a local Ray"
                raise ProcessingError(
                    f"cannot start or reach {where}: {type(error).__name__}: {error}"
                ) from None
        cpus = int(ray.cluster_resources().get("CPU", workers))
        self.workers = workers if address is None else max(cpus, 1)
        self._remote = ray.remote(max_retries=RAY_RETRIES, num_cpus=1)(_call_in_ray_worker)

    def imap_unordered(
        self, fn: Callable[[Any], Any], items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        fn_ref = ray.put(fn)
        waiting = list(range(len(items)))[::-1]
        running: dict[Any, int] = {}
        limit = 2 * self.workers
        try:
            while waiting or running:
                while waiting and len(running) < limit:
                    index = waiting.pop()
                    running[self._remote.remote(fn_ref, items[index])] = index
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    index = running.pop(ref)
                    yield index, self._result(ref)
        finally:
            for ref in running:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)

    def _result(self, ref: Any) -> Any:
        exceptions = self._ray.exceptions
        try:
            return self._ray.get(ref)
        except (exceptions.WorkerCrashedError, exceptions.NodeDiedError) as error:
            return LostWork(f"its Ray worker died {RAY_RETRIES + 1} times ({type(error).__name__})")
        except exceptions.OutOfMemoryError:
            return LostWork(f"its Ray worker ran out of memory {RAY_RETRIES + 1} times")
        except exceptions.RayTaskError as error:
            raise error.as_instanceof_cause() from None

    def close(self) -> None:
        if self._started_here:
            self._ray.shutdown()


def make_engine(name: str, workers: int, address: str | None = None) -> Engine:
    """The engine called ``name`` (``local`` or ``ray``)."""
    if name == "local":
        if address is not None:
            raise ProcessingError("--ray-address needs --engine ray")
        return LocalEngine(workers)
    if name == "ray":
        return RayEngine(workers, address)
    raise ProcessingError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
