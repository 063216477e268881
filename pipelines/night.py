"""The night pipeline: every stage in order, on one or many nights, with a summary.

Nights run concurrently (one driver thread each) and share one executor, so the units of all
nights' stages keep every worker busy. A failing night is recorded and the others go on.

A night that lacks something no stage makes (a second station, a star catalog, element sets)
is not a failure: the stage that needs it is not run (:class:`~stages.base.CannotRun`, status
:data:`~pipelines.runner.NOT_RUN` with what to give), nor are the stages that need its outputs;
the others run, those that read its outputs as optional inputs without them.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from schemas import Archive, ContractError, get_artifact, read_table
from stages.base import STAGES, Stage

from . import provenance as prov
from .currency import HashPrefetch, read_stage_record
from .graph import producers as artifact_producers
from .graph import stage_dependencies, stage_order
from .locks import NightLocked, night_lock
from .runner import NOT_RUN, CannotRun, RunResult, forget_outputs, run_stage
from .stage_io import output_dirs

__all__ = ["NightReport", "run_nights", "run_stages", "night_summary", "Progress",
           "check_night_records", "night_stages"]

log = logging.getLogger("skyrange.night")
_current = threading.local()


@dataclass
class NightReport:
    night: str
    results: list[RunResult] = field(default_factory=list)
    error: str | None = None
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    #: whether the error's traceback is in the night's run.log (not for a night refused
    #: because another writer holds it: its run.log is that writer's)
    logged: bool = True


class Progress:
    """A one-line progress bar per night and stage on a terminal, log lines otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._lock = threading.Lock()
        self._last: dict[tuple[str, str], int] = {}

    def __call__(self, night: str, stage: str, done: int, total: int) -> None:
        with self._lock:
            if self.tty:
                width = 30
                filled = int(width * done / max(total, 1))
                bar = "#" * filled + "-" * (width - filled)
                end = "\n" if done == total else ""
                self.stream.write(f"\r{night} {stage:12s} [{bar}] {done}/{total}{end}")
                self.stream.flush()
            else:
                step = max(total // 10, 1)
                key = (night, stage)
                if done == total or done - self._last.get(key, -step) >= step:
                    self._last[key] = done
                    log.info("%s %s: %d/%d units", night, stage, done, total)


class _NightFilter(logging.Filter):
    def __init__(self, night: str):
        super().__init__()
        self.night = night

    def filter(self, record: logging.LogRecord) -> bool:
        return getattr(_current, "night", None) == self.night


def night_summary(archive: Archive, night: str) -> dict[str, Any]:
    """What a night's outputs say: rows per table, statuses and failure reasons."""
    out: dict[str, Any] = {"tables": {}, "status": {}, "failures": {}}
    for stage_dir in sorted(p for p in archive.night_dir(night).iterdir() if p.is_dir()):
        record = read_stage_record(stage_dir.name, archive, night) \
            if (stage_dir / "_provenance.json").exists() else None
        if record is None:
            continue
        for o in record.get("outputs", []):
            art = get_artifact(o["artifact"])
            if art.storage != "parquet":
                continue
            table = read_table(art, archive.root / o["path"])
            out["tables"][art.name] = out["tables"].get(art.name, 0) + table.num_rows
            if "status" in table.column_names:
                counts = Counter(table.column("status").to_pylist())
                out["status"][art.name] = dict(sorted(counts.items()))
                if "reason" in table.column_names:
                    bad = Counter(
                        f"{s}: {r}" for s, r in zip(table.column("status").to_pylist(),
                                                    table.column("reason").to_pylist(),
                                                    strict=True)
                        if s not in ("ok", "paired") and r)
                    if bad:
                        out["failures"][art.name] = dict(bad.most_common(10))
    return out


def night_stages(archive: Archive, night: str) -> list[type[Stage]]:
    """The stages a night's run runs when none are named: every stage in dependency order,
    but an on-demand one (:attr:`~stages.base.Stage.on_demand`) only once it has run on the
    night (it has a provenance record there): then it is kept current like the others."""
    return [cls for cls in stage_order() if not cls.on_demand
            or archive.provenance_path(night, cls.name).is_file()]


def _run_one(archive: Archive, night: str, stages: list[type[Stage]] | None, configs: dict,
             force: bool, executor, progress) -> NightReport:
    """One night, holding its writer lock (:func:`~pipelines.locks.night_lock`) throughout;
    a night another writer holds is refused (``error``, one line naming the holder).
    ``stages`` None: :func:`night_stages`, chosen once the lock is held."""
    t0 = time.time()
    with contextlib.ExitStack() as held:
        try:
            held.enter_context(night_lock(archive, night, "run"))
        except NightLocked as exc:
            return NightReport(night, error=str(exc), seconds=time.time() - t0, logged=False)
        chosen = stages if stages is not None else night_stages(archive, night)
        return _run_locked(archive, night, chosen, configs, force, executor, progress, t0)


def _run_locked(archive: Archive, night: str, stages: list[type[Stage]], configs: dict,
                force: bool, executor, progress, t0: float) -> NightReport:
    _current.night = night
    report = NightReport(night)
    log_path = archive.night_dir(night) / "run.log"
    handler = logging.FileHandler(log_path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    handler.addFilter(_NightFilter(night))
    handler.setLevel(logging.INFO)
    root = logging.getLogger("skyrange")
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.INFO:
        root.setLevel(logging.INFO)
    try:
        log.info("night %s: running %s", night, ", ".join(s.name for s in stages))
        report.results = run_stages(archive, night, stages, configs, force, executor,
                                    progress)
        report.summary = night_summary(archive, night)
    except (ContractError, OSError, ValueError, KeyError, RuntimeError) as exc:
        report.error = f"{type(exc).__name__}: {exc}"
        # the traceback goes to the night's run.log, not the console: report.error says it
        log.info("night %s failed", night, exc_info=True)
    finally:
        report.seconds = time.time() - t0
        root.removeHandler(handler)
        handler.close()
    return report


def run_stages(archive: Archive, night: str, stages: list[type[Stage]], configs: dict,
               force: bool, executor, progress) -> list[RunResult]:
    """Run ``stages`` (in dependency order) on one night; their results in that order.

    With a cluster, a stage may start beside others once the stages it reads from have
    finished: ``pair`` (driver work, reading every header) runs while the workers calibrate,
    instead of while they wait for the next stage. The driver's own work is serial (one
    interpreter), so a stage starts only while every running stage has sent its units and
    just waits for the workers; ready stages go in the given order (``calibrate`` before
    ``pair``). Without a cluster, in order, one at a time. The first error stops new stages
    and is raised once the running ones have finished (their outputs and records stay valid).

    A stage that cannot run (:class:`CannotRun`) is NOT_RUN with the reason; so is a stage
    that needs its outputs (a required input, or an optional one declared ``needs_producer``),
    with the same reason and ``blocked_by``; a stage that reads them optionally runs, its
    result listing them in ``without``.
    """
    plan = _NightRun(archive, night, stages, configs, force, executor, progress)
    if getattr(executor, "workers", 1) <= 1 or len(stages) <= 1:
        return plan.one_at_a_time()
    return plan.side_by_side()


class _NightRun:
    """One night's run of ``stages``: the results so far, and how to run or block a stage."""

    def __init__(self, archive: Archive, night: str, stages: list[type[Stage]],
                 configs: dict, force: bool, executor, progress):
        self.archive, self.night, self.stages = archive, night, stages
        self.configs, self.force, self.executor, self.progress = configs, force, executor, progress
        self.producers = artifact_producers()
        self.names = {cls.name for cls in stages}
        self.hashes = HashPrefetch()  # the stages side by side share the inputs' hashing
        self.done: dict[str, RunResult] = {}

    def not_run(self, name: str | None) -> RunResult | None:
        result = self.done.get(name) if name is not None else None
        return result if result is not None and result.status == NOT_RUN else None

    def blocked(self, cls: type[Stage]) -> RunResult | None:
        """NOT_RUN if a stage of this run that makes an input it needs did not run."""
        for conn in cls.inputs.values():
            cause = self.not_run(self.producers.get(conn.artifact))
            if cause is not None and (not conn.optional or conn.needs_producer):
                forget_outputs(cls, self.archive, self.night)
                log.info("%s %s: not run (needs %s of stage %s, not run)", self.night, cls.name,
                         conn.artifact, cause.stage)
                return RunResult(cls.name, self.night, NOT_RUN, reason=cause.reason,
                                 blocked_by=cause.stage)
        return None

    def run(self, cls: type[Stage], **hooks) -> RunResult:
        archive, night, producers = self.archive, self.night, self.producers
        # stages of this run, run (or found current) before this one: no need to check them
        upstream = {producers.get(c.artifact) for c in cls.inputs.values()} - {None, cls.name}
        # an on-demand stage that has not run on the night made nothing that could be stale
        checked = all(STAGES[n].on_demand and not archive.provenance_path(night, n).is_file()
                      for n in upstream - self.names)
        without = sorted({c.artifact for c in cls.inputs.values()
                          if c.optional and self.not_run(producers.get(c.artifact)) is not None})
        try:
            result = run_stage(cls(self.configs.get(cls.name)), archive, night, force=self.force,
                               executor=self.executor, progress=self.progress,
                               upstream_checked=checked, hashes=self.hashes, **hooks)
        except CannotRun as exc:
            log.info("%s %s: not run: %s", night, cls.name, exc)
            return RunResult(cls.name, night, NOT_RUN, reason=str(exc))
        result.without = without
        return result

    def one_at_a_time(self) -> list[RunResult]:
        for cls in self.stages:
            self.done[cls.name] = self.blocked(cls) or self.run(cls)
        return [self.done[cls.name] for cls in self.stages]

    def side_by_side(self) -> list[RunResult]:
        """Stages started, in order, as their inputs are ready while every running stage just
        waits for the workers; each in a thread of its own, reporting through ``events``."""
        night, done = self.night, self.done
        events: queue.Queue = queue.Queue()
        deps = stage_dependencies(self.stages)
        todo = [cls for cls in self.stages]
        running: dict[str, bool] = {}  # stage -> whether it only waits for the workers
        ready_outputs: set[str] = set()  # stages whose outputs are written (record to come)
        error: BaseException | None = None
        threads = []
        while todo or running:
            while error is None and todo and all(running.values()):
                ready = [cls for cls in todo
                         if all(d in done or d in ready_outputs for d in deps[cls.name])]
                if not ready:
                    break
                todo.remove(ready[0])
                # (its producers are done: a stage whose outputs are written did run)
                if (result := self.blocked(ready[0])) is not None:
                    done[ready[0].name] = result
                    continue
                running[ready[0].name] = False
                t = threading.Thread(target=self._in_thread, args=(ready[0], events),
                                     name=f"{night}-{ready[0].name}", daemon=True)
                t.start()
                threads.append(t)
            if not running:
                break
            kind, name, value = events.get()
            if kind in ("sent", "ready"):  # waiting for the workers (units, or hashes)
                running[name] = True
                if kind == "ready":
                    ready_outputs.add(name)
                continue
            del running[name]
            if kind == "failed":
                if error is not None:  # the first is raised; the others must not go unseen
                    log.error("night %s: stage %s failed too: %s: %s", night, name,
                              type(value).__name__, value)
                error = error or value
            else:
                done[name] = value
        for t in threads:
            t.join()
        if error is not None:
            raise error
        return [done[cls.name] for cls in self.stages]

    def _in_thread(self, cls: type[Stage], events: queue.Queue) -> None:
        _current.night = self.night  # this thread's log lines go to the night's log
        try:
            result = self.run(cls, dispatched=lambda: events.put(("sent", cls.name, None)),
                              outputs_ready=lambda: events.put(("ready", cls.name, None)))
        except BaseException as exc:  # noqa: BLE001 - raised in the calling thread
            events.put(("failed", cls.name, exc))
        else:
            events.put(("done", cls.name, result))


def check_night_records(archive: Archive, night: str) -> None:
    """Refuse (:class:`~pipelines.provenance.UnsafeRecord`) a night any of whose provenance
    records names a file outside where it may, before anything of the night is touched."""
    for path in sorted(archive.night_dir(night).glob("*/_provenance.json")):
        record = prov.read_record(path)
        if record is not None:
            prov.check_record(record, archive, night, path.parent.name, path,
                              output_dirs(path.parent.name, archive, night))


def run_nights(archive: Archive, nights: list[str], *, stages: list[type[Stage]] | None = None,
               configs: dict[str, Any] | None = None, force: bool = False, executor=None,
               progress=None, parallel_nights: int = 4,
               verify: bool = False) -> list[NightReport]:
    """Run ``stages`` (default: :func:`night_stages` of each night) on each night; reports in
    order.

    Each night is run holding its writer lock; a night another writer holds is refused (its
    report's ``error`` names the holder) and the others go on. ``verify``: every input and
    output is read again to hash it, whatever the hash memo says.

    Raises
    ------
    ContractError
        A night has no manifest; :class:`~pipelines.provenance.UnsafeRecord`: a record of a
        night names a file outside its stage's folder (or night), nothing is run.
    """
    nights = list(dict.fromkeys(nights))  # a night named twice is run once
    for night in nights:
        archive.night_dir(night)
        if not archive.path("night_manifest", night=night).exists():
            raise ContractError(f"night {night}: no night.toml in {archive.night_dir(night)} "
                                f"(nights here: {', '.join(archive.nights()) or 'none'})")
        check_night_records(archive, night)
    configs = configs or {}
    with contextlib.ExitStack() as scope:
        if verify:
            scope.enter_context(prov.rehashing())
        with ThreadPoolExecutor(max_workers=max(1, min(parallel_nights, len(nights)))) as pool:
            futures = [pool.submit(_run_one, archive, n, stages, configs, force, executor,
                                   progress) for n in nights]
            return [f.result() for f in futures]
