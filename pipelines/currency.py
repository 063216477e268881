"""Whether a stage's outputs are current, and the hashes that decide it.

A stage is current when its provenance record shows the same stage version, the same
parameters and the same inputs (by content hash), every recorded output still has its recorded
hash and every external file (:meth:`~stages.base.StageIO.depend`) too. The inputs' hashes are
taken on the cluster's workers when there is one (:class:`HashPrefetch`): the first run of a
night must read every frame once for provenance.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import stat
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from schemas import Archive, sha256_file
from schemas.errors import ContractError
from stages.base import Stage

from . import provenance as prov
from .graph import producers
from .stage_io import MissingInput, input_refs, output_dirs

__all__ = ["StaleInput", "check_producers_current", "read_stage_record", "input_records",
           "stage_params", "is_current", "external_changes", "input_identities",
           "HashPrefetch", "PendingHashes"]

log = logging.getLogger("skyrange.runner")  # the runner's messages, whichever module says them


def read_stage_record(stage: Stage | type[Stage] | str, archive: Archive,
                      night: str) -> dict | None:
    """The provenance record of ``stage`` on ``night``, every path it names checked
    (:func:`prov.check_record`, outputs in :func:`output_dirs`); None if absent or unreadable.

    Raises
    ------
    prov.UnsafeRecord
        The record names a file outside those folders (or its inputs outside the night).
    """
    name = stage if isinstance(stage, str) else stage.name
    return prov.read_checked_record(archive, night, name, output_dirs(stage, archive, night))


class StaleInput(ContractError):
    """An input was made from inputs that have changed since: its producer must run first."""


def check_producers_current(stage: Stage | type[Stage], archive: Archive, night: str, *,
                            strict: bool = False) -> None:
    """Warn (or with ``strict``, refuse) when an input's producing stage ran before its own
    inputs last changed.

    Running one stage by hand after an upstream one (``--stage``) would otherwise read a
    stale table made before the upstream change; the whole-night run orders stages so this
    never happens. A warning, not a refusal by default: a stage may be run alone on purpose, to
    see how it meets a damaged input (a frame corrupted after pairing).
    """
    made_by = producers()
    for conn in stage.inputs.values():
        name = made_by.get(conn.artifact)
        if name is None or name == stage.name:
            continue
        record = read_stage_record(name, archive, night)
        if record is None:
            continue
        for rec in record.get("inputs", []):
            path = archive.root / rec["path"]
            if not path.is_file() or prov.content_hash(path, archive.root) != rec["sha256"]:
                message = (f"stage {stage.name}: input {conn.artifact} is stale: stage {name} "
                           f"made it before {rec['path']} changed; run stage {name!r} first "
                           "(or the whole night)")
                if strict:
                    raise StaleInput(message)
                log.warning("%s %s", night, message)
                break


def input_records(stage: Stage | type[Stage], archive: Archive, night: str,
                  refs: dict[str, list] | None = None) -> list[dict]:
    """The record of every input (of :func:`input_refs`, or ``refs``): path, data id, sha256."""
    records = []
    for found in (refs if refs is not None else input_refs(stage, archive, night)).values():
        for ref in found:
            records.append(prov.file_record(archive.root, ref.artifact, ref.id, ref.path))
    return sorted(records, key=lambda r: (r["artifact"], r["path"]))


def stage_params(stage: Stage) -> dict[str, Any]:
    """The config as the record stores it (JSON types: a tuple compares equal as a list)."""
    values = dict(sorted(dataclasses.asdict(stage.config).items()))
    return json.loads(json.dumps(values, default=str))


def is_current(record: dict | None, stage: Stage, params: dict, inputs: list[dict],
                archive: Archive) -> tuple[bool, str]:
    """Whether ``record`` shows ``stage`` current with ``params`` and ``inputs`` (records of
    :func:`input_records`), and why not in words ("up to date" if it is)."""
    if record is None:
        return False, "no provenance record"
    if record.get("stage_version") != stage.version:
        return False, f"stage version {record.get('stage_version')} -> {stage.version}"
    if record.get("params") != params:
        return False, "parameters changed"
    if record.get("inputs") != inputs:
        return False, "inputs changed"
    for out in record.get("outputs", []):
        path = archive.root / out["path"]
        if not path.is_file() or prov.content_hash(path, archive.root) != out["sha256"]:
            return False, f"output {out['path']} missing or changed"
    changed = external_changes(record, archive)
    if changed:
        return False, f"file {changed[0]} changed"
    return True, "up to date"


def external_changes(record: dict, archive: Archive) -> list[str]:
    """The recorded external files that are gone or no longer have their recorded hash."""
    changed = []
    for ext in record.get("external_inputs", []):
        path = Path(ext["path"])  # (a record checked by prov.check_record)
        path = path if path.is_absolute() else archive.root / path
        try:
            st = path.lstat()
        except OSError:
            changed.append(ext["path"])
            continue
        # only a regular file of the recorded size is read (a forged record must not make
        # run read a device, a fifo or a huge file outside the archive)
        size = ext.get("size")
        if (not stat.S_ISREG(st.st_mode) or (isinstance(size, int) and st.st_size != size)
                or sha256_file(path) != ext["sha256"]):
            changed.append(ext["path"])
    return changed


def input_identities(refs: dict[str, list], archive: Archive) -> dict[str, tuple]:
    """(inode, size, mtime, ctime) of every input by path under the root: any rewrite changes
    them (an atomic write gives a new inode; a restored mtime still leaves a new ctime)."""
    out = {}
    for found in refs.values():
        for ref in found:
            rel = os.path.relpath(ref.path, archive.root)
            try:
                st = os.stat(ref.path)
            except FileNotFoundError:
                out[rel] = None
                continue
            out[rel] = (st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    return dict(sorted(out.items()))


def _hash_files(paths: tuple[str, ...]) -> list[tuple[str, tuple, str]]:
    """On a worker: (path, stat key (:func:`prov.stat_key`) before reading, sha256) of each
    file."""
    out = []
    for p in paths:
        key = prov.stat_key(os.stat(p))
        digest = sha256_file(p)
        if prov.stat_key(os.stat(p)) == key:  # unchanged while it was read
            out.append((p, key, digest))
    return out


@dataclass
class PendingHashes:
    """Hashes under way on the workers: this stage's, and other stages' it waits for."""

    todo: list[str]
    done: threading.Event
    waits: list[threading.Event]
    thread: threading.Thread | None = None
    error: BaseException | None = None

    def wait(self) -> None:
        """Wait until this stage's hashes and those it shares with other stages are known (a
        file whose hash failed is hashed again here, by input_records)."""
        if self.thread is not None:
            self.thread.join()
        for event in self.waits:
            event.wait()
        if self.error is not None:
            log.warning("hashing inputs on the cluster failed (%s); hashing them here",
                        self.error)


class HashPrefetch:
    """The input files one run has being hashed on the cluster's workers, each with the event
    set once its hash is known.

    Stages that run side by side (pair and catalog both read every frame) share the work:
    files another stage is having hashed are waited for, not sent again. The night pipeline
    gives one to all the stages of a night; a stage run alone has its own.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._inflight: dict[str, threading.Event] = {}

    def in_flight(self) -> list[str]:
        """The files being hashed now."""
        with self._lock:
            return sorted(self._inflight)

    def start(self, stage: Stage, archive: Archive, night: str, executor,
              refs: dict[str, list] | None = None, background: bool = False):
        """Start hashing the inputs not hashed before on the cluster's workers, not one by
        one here: the first run of a night must read every frame once for provenance (~8 ms a
        frame). ``background``: after any other work sent to the cluster (the stage's own
        units), so that hashing fills the workers' idle time at the end of a stage.
        Returns the :class:`PendingHashes`, or None if nothing is sent."""
        workers = getattr(executor, "workers", 1)
        if executor is None or workers <= 1 or not getattr(executor, "ready", True):
            return None  # no cluster, or one still starting: hashing here overlaps its start
        if refs is None:
            try:
                refs = input_refs(stage, archive, night)
            except MissingInput:
                return None  # input_records says so, with the message
        paths = [r for rs in refs.values() for r in rs]
        unknown = sorted(str(r.path) for r in paths if not prov.known_hash(r.path, archive.root))
        todo, mine, waits = self._claim(unknown, workers)
        if not todo and not waits:
            return None
        size = -(-len(todo) // (4 * workers)) if todo else 1
        calls = [(tuple(todo[i:i + size]),) for i in range(0, len(todo), size)]
        try:
            results = (executor.map_unordered(_hash_files, calls,
                                              priority=-1 if background else 0)
                       if calls else iter(()))
        except BaseException:
            self._release(todo, mine)
            raise
        pending = PendingHashes(todo, mine, waits)
        # The hashes are taken in as they arrive, by a thread of their own: other stages
        # waiting for these files go on as soon as they are known, whatever this stage does
        # meanwhile (or if it fails), and the files are always released.
        pending.thread = threading.Thread(target=self._collect,
                                          args=(pending, results, archive),
                                          name=f"{night}-{stage.name}-hashes", daemon=True)
        pending.thread.start()
        return pending

    def _claim(self, unknown: list[str], workers: int):
        """The files of ``unknown`` to send (none if too few to be worth it), the event that
        tells they are known, and the events of those another stage is having hashed."""
        with self._lock:
            waits = {id(e): e for p in unknown if (e := self._inflight.get(p)) is not None}
            todo = [p for p in unknown if p not in self._inflight]
            if len(todo) < 4 * workers:
                todo = []
            mine = threading.Event()
            for p in todo:
                self._inflight[p] = mine
        return todo, mine, list(waits.values())

    def _release(self, paths: list[str], event: threading.Event) -> None:
        with self._lock:
            for p in paths:
                if self._inflight.get(p) is event:
                    del self._inflight[p]
        event.set()

    def _collect(self, pending: PendingHashes, results, archive: Archive) -> None:
        try:
            for batch in results:
                for p, key, digest in batch:
                    st = os.stat(p)
                    if prov.stat_key(st) == tuple(key):
                        prov.remember(Path(p), st, digest, archive.root)
        except BaseException as exc:  # noqa: BLE001 - the stage sees it in PendingHashes.wait
            pending.error = exc
        finally:
            self._release(pending.todo, pending.done)
