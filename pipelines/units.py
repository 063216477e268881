"""A partitioned stage's units (:meth:`~stages.base.Stage.units`): sent to the executor in
batches, each result kept as a scratch part until the merge, so a killed run resumes from its
finished units."""

from __future__ import annotations

import hashlib
import json
import logging
import pickle
import shutil
import time
from pathlib import Path
from typing import Any

from schemas import Archive, atomic_write, validate_id
from schemas.errors import ContractError
from stages.base import Stage

from .executors import tune_worker_malloc
from .stage_io import ArchiveIO, ReadOnlyIO

__all__ = ["run_units", "run_batch", "batches"]

log = logging.getLogger("skyrange.runner")  # the runner's messages, whichever module says them


def run_batch(stage: Stage, root: str, night: str, units: tuple[str, ...],
              parts: str | None = None) -> list:
    """Several units in one task: a task costs the scheduler ~10 ms, as much as a small unit.
    Each comes back as (unit, result, seconds it took here, whether its part was saved).

    Each result is also saved here as a scratch part under ``parts`` (see :func:`run_units`),
    so the driver, which shares the machine with the workers, does not pickle them all again.
    A worker that cannot write there (another machine's view of the archive) leaves that to
    the driver.
    """
    tune_worker_malloc()  # a worker of someone else's dask cluster (`dask worker`)
    io = ReadOnlyIO(stage, Archive(root), night)
    out = []
    for unit in units:
        t0 = time.perf_counter()
        result = stage.run_unit(io, unit)
        seconds = time.perf_counter() - t0
        out.append((unit, result, seconds, parts is not None and _save_part(parts, unit,
                                                                             result)))
    return out


def _save_part(parts: str | Path, unit: str, result: Any) -> bool:
    # Scratch: no fsync. A part lost to a power cut is recomputed; a torn one fails to unpickle
    # when the run resumes and is recomputed too.
    try:
        with atomic_write(Path(parts) / f"{unit}.pkl", durable=False) as fh:
            pickle.dump(result, fh, protocol=pickle.HIGHEST_PROTOCOL)
    except OSError:
        return False
    return True


def _saved_parts(parts: Path, units: list[str]) -> dict[str, Any]:
    """The results of the units a killed run finished (a torn part is removed: redone)."""
    done: dict[str, Any] = {}
    for unit in units:
        path = parts / f"{unit}.pkl"
        if path.is_file():
            try:
                done[unit] = pickle.loads(path.read_bytes())
            except (pickle.UnpicklingError, EOFError, AttributeError, ValueError):
                path.unlink()
    return done


def batches(units: list[str], workers: int) -> list[tuple[str, ...]]:
    """Tasks of shrinking size (guided self-scheduling): each takes a quarter of what is left
    per worker, so there are few tasks, yet the last ones are single units and the workers
    finish together. One unit per task without a cluster."""
    if workers <= 1:
        return [(u,) for u in units]
    out, i = [], 0
    while i < len(units):
        size = max(1, -(-(len(units) - i) // (4 * workers)))
        out.append(tuple(units[i:i + size]))
        i += size
    return out


def run_units(stage: Stage, io: ArchiveIO, units: list[str], params: dict, inputs: dict,
              executor, progress, dispatched=None) -> list[tuple[str, float, int]]:
    """Run the units not yet done, keeping each result as a scratch part until the merge.

    Parts live under ``<night>/<stage>/_parts/<digest>/``, keyed by the stage version,
    parameters and the inputs' paths, sizes and times (any rewrite changes them; hashes may
    not be known yet), so a run killed at any point resumes from its finished units and
    never reuses a part made from other inputs. They go once the merge is written.
    """
    units = [validate_id(u, "unit") for u in units]
    if len(set(units)) != len(units):
        raise ContractError(f"stage {stage.name}: units are not unique")
    key = json.dumps({"stage": stage.name, "version": stage.version, "params": params,
                      "inputs": inputs}, sort_keys=True, default=str).encode()
    parts_root = io.out.stage_dir(io.night, stage.name) / "_parts"
    parts = parts_root / hashlib.sha256(key).hexdigest()[:20]
    done = _saved_parts(parts, units)
    # Dearest first (longest-processing-time order), so that the last units to go out, while
    # the other workers finish, are short ones; the merge still gets them in unit order.
    todo = sorted((u for u in units if u not in done), key=lambda u: -stage.unit_cost(u))
    if done:
        log.info("%s %s: resuming, %d of %d units already done", io.night, stage.name,
                 len(done), len(units))
    if progress:
        progress(io.night, stage.name, len(done), len(units))
    calls = [(stage, str(io.archive.root), io.night, batch, str(parts))
             for batch in batches(todo, getattr(executor, "workers", 1))]
    times: dict[str, tuple[float, int]] = {}
    results = executor.map_unordered(run_batch, calls)
    if dispatched is not None:
        dispatched()
    for batch in results:
        for unit, result, seconds, saved in batch:
            times[unit] = (seconds, stage.unit_items(unit, result))
            if not saved and not _save_part(parts, unit, result):
                raise OSError(f"stage {stage.name}: cannot save the result of unit {unit} "
                              f"under {parts}")
            done[unit] = result
        if progress:
            progress(io.night, stage.name, len(done), len(units))
    stage.merge(io, [(u, done[u]) for u in units])
    shutil.rmtree(parts_root, ignore_errors=True)
    return [(u, *times[u]) for u in units if u in times]
