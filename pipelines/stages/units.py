"""Work units: each written under `.partial` and renamed, run on a local pool or a Dask cluster."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from pipelines.store import PARTIAL, Artifact, file_digest, remove_path

UNIT_SUMMARY = "unit.json"


@dataclass(frozen=True)
class Unit:
    """One piece of a stage's work: a name (its folder) and its function's keyword arguments."""

    name: str
    kwargs: dict = field(default_factory=dict)


@dataclass
class UnitReport:
    """What a stage's units did."""

    done: int = 0
    skipped: int = 0
    seconds: float = 0.0
    results: dict = field(default_factory=dict)
    redone: str = ""  # why the artifact's manifest was damaged, when the run redid it

    def line(self, stage: str, key: str) -> str:
        """The closing line of a stage."""
        per = self.seconds / self.done if self.done else 0.0
        line = (
            f"{stage} {key}: {self.done} units done, {self.skipped} skipped, {per:.2f} s per unit"
        )
        return line + (f", redone after a {self.redone}" if self.redone else "")


def execute_unit(fn: Callable, artifact: Artifact, unit: Unit) -> dict:
    """Run one unit into its `.partial` folder, record its summary, commit it by rename."""
    start = time.perf_counter()
    with artifact.unit(unit.name) as tmp:
        tmp.mkdir(parents=True, exist_ok=True)
        result = fn(tmp, **unit.kwargs) or {}
        result = {**result, "seconds": time.perf_counter() - start, "digest": unit_digest(tmp)}
        (tmp / UNIT_SUMMARY).write_text(json.dumps(result, sort_keys=True, default=str))
    return result


def unit_digest(folder: Path) -> str:
    """sha256 over a unit's files (relative names and bytes), its own summary excepted."""
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p.name != UNIT_SUMMARY):
        h.update(str(path.relative_to(folder)).encode())
        file_digest(path, h)
    return h.hexdigest()


def damaged_units(artifact: Artifact, recorded: dict) -> list[str]:
    """Units whose files no longer match the digests recorded in the manifest (or are gone)."""
    bad = []
    for name, info in recorded.items():
        folder = artifact.unit_path(name)
        if not folder.is_dir() or unit_digest(folder) != info.get("digest"):
            bad.append(name)
    return bad


def damaged(artifact: Artifact, manifest: dict) -> list[str]:
    """The units and top-level files (a model) of a manifest that no longer match their digests."""
    bad = damaged_units(artifact, manifest.get("units") or {})
    for name, digest in (manifest.get("files") or {}).items():
        path = artifact.path / name
        if not path.is_file() or file_digest(path) != digest:
            bad.append(name)
    return bad


def drop_unsound(artifact: Artifact, units: list[Unit]) -> None:
    """Remove the committed units whose files no longer match the digest in their own summary."""
    for unit in units:
        folder = artifact.unit_path(unit.name)
        if not folder.is_dir():
            continue
        try:
            digest = read_unit(artifact, unit.name).get("digest")
        except (OSError, ValueError, AttributeError):
            digest = None
        if digest != unit_digest(folder):
            remove_path(folder)


def repair(artifact: Artifact) -> list[str]:
    """Check a finished artifact; drop its damaged units and its manifest so a rerun redoes them."""
    if not artifact.done:
        return []
    manifest = artifact.manifest()
    bad = damaged(artifact, manifest)
    if bad:
        for name in bad:
            if name in manifest.get("units", {}):
                remove_path(artifact.unit_path(name))
        artifact.manifest_path.unlink()
    return bad


def read_unit(artifact: Artifact, name: str) -> dict:
    """The summary a committed unit recorded."""
    return json.loads((artifact.unit_path(name) / UNIT_SUMMARY).read_text())


def run_units(
    fn: Callable,
    artifact: Artifact,
    units: list[Unit],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    desc: str = "",
) -> UnitReport:
    """Run the units not yet committed, skipping finished ones; results keyed by unit name.

    Under a damaged manifest the units' digests are checked against their own summaries instead,
    and the report says why the artifact is being redone."""
    report = UnitReport()
    if artifact.damage:
        report.redone = artifact.damage.split(": ", 1)[-1]
        drop_unsound(artifact, units)
    todo = []
    for unit in units:
        if artifact.unit_done(unit.name):
            report.skipped += 1
            report.results[unit.name] = read_unit(artifact, unit.name)
        else:
            todo.append(unit)
    bar = tqdm(
        total=len(units),
        initial=report.skipped,
        desc=desc or artifact.stage,
        unit="unit",
        disable=not progress,
        dynamic_ncols=True,
    )
    start, samples = time.perf_counter(), 0
    try:
        for name, result in _dispatch(fn, artifact, todo, workers, scheduler):
            report.done += 1
            report.seconds += result.get("seconds", 0.0)
            report.results[name] = result
            samples += result.get("samples", 0)
            rate = f", {samples / (time.perf_counter() - start):.1f} samples/s" if samples else ""
            bar.set_postfix_str(name + rate, refresh=False)
            bar.update()
    finally:
        bar.close()
    return report


def _dispatch(fn, artifact, todo, workers, scheduler):
    """Yield (unit name, result) as units finish, in-process, on a process pool or on Dask."""
    if scheduler:
        yield from _dispatch_dask(fn, artifact, todo, scheduler)
    elif workers <= 1 or len(todo) <= 1:
        for unit in todo:
            yield unit.name, execute_unit(fn, artifact, unit)
    else:
        with _pool(workers) as pool:
            futures = {pool.submit(execute_unit, fn, artifact, u): u.name for u in todo}
            yield from _as_finished(pool, futures, lambda: drop_partials(artifact, todo))


def run_calls(calls: list[tuple[Callable, tuple]], workers: int, desc: str, progress: bool):
    """Run independent calls `(fn, args)` side by side, one per worker process with its share of
    the cores (in this process when workers <= 1); yield their results as they finish."""
    with tqdm(total=len(calls), desc=desc, unit="job", disable=not progress) as bar:
        if workers <= 1 or len(calls) <= 1:
            for fn, args in calls:
                yield fn(*args)
                bar.update()
            return
        with _pool(min(workers, len(calls))) as pool:
            futures = {pool.submit(fn, *args): i for i, (fn, args) in enumerate(calls)}
            for _, result in _as_finished(pool, futures):
                yield result
                bar.update()


def side_by_side(session, calls: list[tuple], desc: str):
    """Run trainings `(fn, session, args, done)`, one per local worker, each in one thread: two
    single-threaded trainings together step 1.2x to 1.6x as many samples a second as one in
    two threads (docs/performance.md). Those done already, and all under torchrun or a Dask
    scheduler, run in this process; yields each closing line as it finishes."""
    for fn, s, args, _ in [c for c in calls if c[3]]:
        yield fn(s, *args)  # says it is done, without starting a worker
    todo = [c for c in calls if not c[3]]
    workers = session.workers
    if session.scheduler or int(os.environ.get("WORLD_SIZE", "1")) > 1 or len(todo) <= 1:
        workers = 1
    solo = {"quiet": True, "workers": 1} if workers > 1 else {}
    jobs = [(fn, (dataclasses.replace(s, **solo), *args)) for fn, s, args, _ in todo]
    yield from run_calls(jobs, workers, desc, session.progress and workers > 1)


@contextlib.contextmanager
def _pool(workers: int):
    """A spawn pool of `workers` processes, each capped to its share of the cores."""
    share = max(1, (os.cpu_count() or 1) // workers)
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(), share)
    ) as pool:
        yield pool


def _as_finished(pool: cf.ProcessPoolExecutor, futures: dict, cleanup: Callable = lambda: None):
    """Yield (futures[f], f.result()) as futures finish; on an error or interrupt stop the pool
    at once and clean up before re-raising."""
    pending = set(futures)
    try:
        while pending:
            # timed: a Ctrl-C the kernel hands to another of this process's threads (the pool's)
            # is only raised here once the main thread wakes
            done, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                yield futures[fut], fut.result()
    except BaseException:
        _stop(pool)
        cleanup()
        raise


STOP_WAIT_S = 5.0  # a terminated worker gets this long to exit before it is killed


def _stop(pool: cf.ProcessPoolExecutor) -> None:
    """Start no queued unit and drop the running ones now instead of waiting for them (Ctrl-C and
    SIGTERM end a stage at once); returns once the workers are gone, so none writes after it."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.terminate()
    deadline = time.monotonic() + STOP_WAIT_S
    for proc in processes:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.exitcode is None:
            proc.kill()
            proc.join(1.0)


def drop_partials(artifact: Artifact, units: list[Unit]) -> None:
    """Remove the `.partial` folders of units that were dropped before they were committed."""
    for unit in units:
        final = artifact.unit_path(unit.name)
        remove_path(final.with_name(final.name + PARTIAL))


def _init_worker(parent: int, threads: int) -> None:
    """In a pool worker: its share of the cores, Ctrl-C left to the stage process (it stops the
    pool), and an exit at once when the stage process is gone (even after SIGKILL) instead of
    going on with queued units."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _limit_threads(threads)
    _exit_with_parent(parent)


def _limit_threads(threads: int) -> None:
    """Cap numba's, torch's (OpenMP) and the software rasteriser's threads per worker, so that
    N workers together run no more threads than there are cores."""
    # numba reads NUMBA_NUM_THREADS when first imported; a larger pool left idle beside torch's
    # made every worker of two several times slower (both pools' threads spin while waiting)
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    os.environ["OMP_NUM_THREADS"] = str(threads)  # torch reads it when first imported
    import numba

    os.environ["LP_NUM_THREADS"] = str(threads if threads > 1 else 0)  # 0: draw in this thread
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _exit_with_parent(parent: int) -> None:
    """Exit this worker when the stage process is gone."""

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _dispatch_dask(fn, artifact, todo, scheduler):
    """Send the same units to a Dask distributed cluster; workers write to the shared workspace."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("--scheduler needs Dask: pip install 'reachnav[dask]'") from None
    with Client(scheduler) as client:
        futures = {
            client.submit(
                execute_unit, fn, artifact, u, key=f"{artifact.key}-{u.name}", pure=False
            ): u.name
            for u in todo
        }
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        except BaseException:
            client.cancel(list(futures))
            raise
