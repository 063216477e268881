"""``skyrange audit``: re-run stages from their provenance records and compare outputs.

Every input and every output a record names is read again and hashed (never through the hash
memo): a file that is not what its record says is a difference, named, and so is an output the
re-run makes otherwise. The night's writer lock is held throughout (pipelines.locks), so a run
cannot change the night under the audit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from schemas import Archive, get_artifact, read_artifact, sha256_file
from schemas.errors import ContractError
from stages.base import STAGES

from . import provenance as prov
from .currency import external_changes, read_stage_record
from .executors import scratch_folder
from .locks import night_lock
from .runner import run_stage

__all__ = ["OutputVerdict", "StageAudit", "audit_night", "describe_difference"]


@dataclass
class OutputVerdict:
    path: str
    verdict: str  # "identical", "differs", "missing"
    detail: str = ""


@dataclass
class StageAudit:
    stage: str
    night: str
    outputs: list[OutputVerdict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: inputs (and external files) that are not what the record says: "differs" (changed,
    #: or new since the record) or "missing"; inputs as recorded are not listed
    inputs: list[OutputVerdict] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.inputs and all(o.verdict == "identical" for o in self.outputs)


def _table_difference(a: pa.Table, b: pa.Table) -> str:
    if a.schema != b.schema:
        return f"schemas differ: {a.schema.names} vs {b.schema.names}"
    if a.num_rows != b.num_rows:
        return f"{a.num_rows} rows archived, {b.num_rows} re-made"
    parts = []
    for name in a.column_names:
        ca, cb = a.column(name), b.column(name)
        if ca.equals(cb):
            continue
        try:
            va, vb = ca.to_numpy(zero_copy_only=False), cb.to_numpy(zero_copy_only=False)
            bad = va != vb
            if va.dtype.kind == "f":
                bad &= ~(np.isnan(va) & np.isnan(vb))
                worst = float(np.nanmax(np.abs(va[bad] - vb[bad]))) if bad.any() else 0.0
                parts.append(f"column {name!r}: {int(bad.sum())} rows differ (max |d| {worst:g})")
            else:
                parts.append(f"column {name!r}: {int(np.sum(bad))} rows differ")
        except (pa.ArrowInvalid, TypeError, ValueError):
            parts.append(f"column {name!r} differs")
    return "; ".join(parts) or "same values, different bytes (encoding)"


def _bytes_difference(a: Path, b: Path) -> str:
    da, db = a.read_bytes(), b.read_bytes()
    if len(da) != len(db):
        return f"{len(da)} bytes archived, {len(db)} re-made"
    first = next(i for i, (x, y) in enumerate(zip(da, db, strict=True)) if x != y)
    count = sum(x != y for x, y in zip(da, db, strict=True))
    return f"{count} bytes differ, first at offset {first}"


def describe_difference(artifact: str, archived: Path, remade: Path) -> str:
    """A short human description of how two instances of an artifact differ."""
    art = get_artifact(artifact)
    try:
        a = read_artifact(art, archived)
    except ContractError as exc:
        return (f"archived file no longer readable ({exc.args[0]}); "
                f"{_bytes_difference(archived, remade)}")
    b = read_artifact(art, remade)
    if art.storage == "parquet":
        return _table_difference(a, b)
    if art.storage == "fits":
        (ia, ha), (ib, hb) = a, b
        if ia.shape != ib.shape:
            return f"image shape {ia.shape} archived, {ib.shape} re-made"
        bad = ia != ib
        if bad.any():
            d = np.abs(ia.astype(np.float64) - ib.astype(np.float64))
            return f"{int(bad.sum())} pixels differ (max |d| {d.max():g})"
        if ha != hb:
            return "header differs"
    return _bytes_difference(archived, remade)


def _input_verdicts(cls, archive: Archive, night: str, record: dict) -> list[OutputVerdict]:
    """Each input of the stage now, and each the record lists, hashed by reading it: those not
    as recorded (changed, gone, or new since the record)."""
    recorded = {i["path"]: i for i in record.get("inputs", [])}
    now = {archive.relative(ref.path): ref.path for conn in cls.inputs.values()
           for ref in archive.find(conn.artifact, night=night)}
    out = []
    for rel in sorted(recorded.keys() | now.keys()):
        path = archive.root / rel  # (a checked record: inside the night)
        if rel not in recorded:
            out.append(OutputVerdict(rel, "differs", "input new since the record"))
        elif not path.is_file():
            out.append(OutputVerdict(rel, "missing", "input gone since the record"))
        elif (digest := sha256_file(path)) != recorded[rel].get("sha256"):
            out.append(OutputVerdict(rel, "differs", "input changed since the record (sha256 "
                                     f"{str(recorded[rel].get('sha256'))[:12]} recorded, "
                                     f"{digest[:12]} now)"))
    for rel in external_changes(record, archive):
        out.append(OutputVerdict(rel, "differs", "external file changed or gone since the "
                                                 "record"))
    return out


def _output_verdict(out: dict, archived: Path, remade: Path) -> OutputVerdict:
    """One recorded output: the archived file against its record and against the re-made one."""
    if not remade.is_file():
        return OutputVerdict(out["path"], "differs", "the re-run did not write it")
    if not archived.is_file():
        return OutputVerdict(out["path"], "missing", "not in the archive any more")
    archived_hash, remade_hash = sha256_file(archived), sha256_file(remade)
    if archived_hash == remade_hash == out.get("sha256"):
        return OutputVerdict(out["path"], "identical")
    parts = []
    if archived_hash != out.get("sha256"):
        parts.append(f"changed since the record (sha256 {str(out.get('sha256'))[:12]} "
                     f"recorded, {archived_hash[:12]} now)")
    parts.append(describe_difference(out["artifact"], archived, remade)
                 if archived_hash != remade_hash else "the re-run makes the archived bytes")
    # one line each (a reader's message may hold newlines: pyarrow's thrift errors do)
    return OutputVerdict(out["path"], "differs", " ".join("; ".join(parts).split()))


def audit_night(archive: Archive, night: str, stage: str | None = None) -> list[StageAudit]:
    """Re-run each recorded stage of ``night`` (or only ``stage``) into a temporary folder.

    Every input and output the record names is hashed by reading it. Each output of the
    record is compared with its record and with the re-made one: identical, differs (with a
    description) or missing; each input not as recorded (changed, gone, new) is a difference
    too (:attr:`StageAudit.inputs`). Holds the night's writer lock.

    Raises
    ------
    ContractError
        No record to audit, an unknown stage; :class:`~pipelines.provenance.UnsafeRecord` a
        record naming a file outside its stage's folder (or night);
        :class:`~pipelines.locks.NightLocked` another writer holds the night.
    """
    with night_lock(archive, night, "audit"):
        return _audit(archive, night, stage)


def _audit(archive: Archive, night: str, stage: str | None) -> list[StageAudit]:
    names = [stage] if stage else sorted(
        p.parent.name for p in archive.night_dir(night).glob("*/_provenance.json"))
    if not names:
        raise ContractError(f"night {night}: no provenance records to audit in "
                            f"{archive.night_dir(night)}")
    results = []
    for name in names:
        record = read_stage_record(name, archive, night)
        if record is None:
            raise ContractError(f"night {night}: stage {name!r} has no readable provenance "
                                f"record at {archive.provenance_path(night, name)}")
        if name not in STAGES:
            raise ContractError(f"stage {name!r} of the record is not a known stage "
                                f"(known: {', '.join(sorted(STAGES))})")
        cls = STAGES[name]
        result = StageAudit(name, night)
        if record.get("stage_version") != cls.version:
            result.notes.append(f"recorded by stage version {record.get('stage_version')}, "
                                f"re-run with {cls.version}")
        rec_commit = (record.get("git") or {}).get("commit")
        now_commit = prov.git_state().get("commit")
        if rec_commit and now_commit and rec_commit != now_commit:
            result.notes.append(f"recorded at commit {rec_commit[:12]}, re-run at "
                                f"{now_commit[:12]}")
        result.inputs = _input_verdicts(cls, archive, night, record)
        stage_obj = cls(cls.config_from(record.get("params", {})))
        # named for this process: removed however the block ends, or by the next run or
        # audit if this process is killed (pipelines/executors.py)
        with scratch_folder(f"audit-{name.lower()}") as tmp:
            scratch = Archive(tmp)
            run_stage(stage_obj, archive, night, out=scratch, force=True, record=False)
            for out in record.get("outputs", []):
                result.outputs.append(_output_verdict(out, archive.root / out["path"],
                                                      scratch.root / out["path"]))
            recorded = {o["path"] for o in record.get("outputs", [])}
            for extra in sorted(p for p in scratch.root.rglob("*") if p.is_file()):
                rel = extra.relative_to(scratch.root).as_posix()
                if rel not in recorded:
                    result.outputs.append(OutputVerdict(rel, "differs",
                                                        "written by the re-run, not recorded"))
        results.append(result)
    return results
