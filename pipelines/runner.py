"""Running a stage on a night: resolve paths, record provenance, skip what is current.

A stage's outputs are current when its provenance record shows the same stage version, the same
parameters and the same inputs (by content hash), and every recorded output still has its
recorded hash (:mod:`.currency`). Otherwise the stage runs: the old record is removed first (so
a run killed half way never leaves a record that vouches for partial outputs), outputs are
written atomically, outputs of the previous run that this run did not write are removed, and
the new record is written last.

The runner's other concerns have modules of their own: the stage graph (:mod:`.graph`), what a
stage reads and writes (:mod:`.stage_io`), currency and hashing (:mod:`.currency`), the units of
a partitioned stage (:mod:`.units`). Their public names used elsewhere are importable here too.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import PurePosixPath

from schemas import Archive, DataRef, FrameError, get_artifact, sync_files
from schemas.errors import ContractError
from stages.base import CannotRun, Stage

from . import provenance as prov
from .currency import (
    HashPrefetch,
    StaleInput,
    check_producers_current,
    external_changes,
    input_identities,
    input_records,
    is_current,
    read_stage_record,
    stage_params,
)
from .executors import SerialExecutor
from .graph import stage_dependencies, stage_order
from .stage_io import (
    ArchiveIO,
    MissingInput,
    MissingPrerequisite,
    artifact_pattern,
    input_refs,
    output_dirs,
)
from .units import run_units

__all__ = ["RunResult", "run_stage", "stage_order", "stage_dependencies", "input_records",
           "ArchiveIO", "MissingInput", "MissingPrerequisite", "NeedsTwoStations", "CannotRun",
           "StaleInput", "check_producers_current", "stereo_problem", "forget_outputs",
           "NOT_RUN", "output_dirs", "read_stage_record", "external_changes", "HashPrefetch"]

log = logging.getLogger("skyrange.runner")


class NeedsTwoStations(CannotRun):
    """A stereo stage (:attr:`Stage.needs_stereo`) on a night of one station."""


#: :attr:`RunResult.status` of a stage that could not run (:class:`CannotRun`) or that needs
#: the outputs of one that could not
NOT_RUN = "not run"


@dataclass
class RunResult:
    stage: str
    night: str
    status: str  # "ran", "skipped" (current) or NOT_RUN
    outputs: list[DataRef] = field(default_factory=list)
    seconds: float = 0.0
    #: why it was skipped; for NOT_RUN, what the night lacks and how to give it
    reason: str = ""
    #: per unit run (not resumed): (unit, seconds on its worker, items it covered: frames or
    #: pairs, see :meth:`Stage.unit_items`), in unit order
    unit_times: list[tuple[str, float, int]] = field(default_factory=list)
    #: what the stage found that the user must see (:meth:`StageIO.warn`), also when skipped
    warnings: list[str] = field(default_factory=list)
    #: set by the night pipeline: optional inputs the stage went without because the stage
    #: that makes them did not run (artifact names)
    without: list[str] = field(default_factory=list)
    #: for NOT_RUN by the night pipeline: the stage of this run whose outputs it needed
    blocked_by: str = ""


def stereo_problem(archive: Archive, night: str) -> str | None:
    """Why ``night`` is not a stereo night (fewer than two stations in its manifest), in words
    that say what to give; None if it is. (A station of the manifest without frames is the
    pair stage's to find: it reads the frames.)"""
    manifest = archive.manifest(night)
    if len(manifest.stations) >= 2:
        return None
    raw = archive.night_dir(night) / "raw"
    return (f"night {night} has one station ({', '.join(s.id for s in manifest.stations)}); "
            "the stereo stages need two: merge the other station's archive (`skyrange merge "
            f"ARCHIVE --night {night}`), or add it to night.toml ([[stations]]) with its "
            f"frames in {raw}/<station>/")


def forget_outputs(stage: Stage | type[Stage], archive: Archive, night: str) -> list[str]:
    """Remove the provenance record of ``stage`` on ``night`` and the outputs it vouches for.

    For a stage that cannot run now: outputs of an earlier run no longer follow from the
    night's inputs, and a later stage must not read them (it would be found current, or
    identify detections with element sets that are gone). Returns the removed paths.
    """
    rec_path = archive.provenance_path(night, stage.name)
    removed = _forget(read_stage_record(stage, archive, night), archive)
    rec_path.unlink(missing_ok=True)
    if removed:
        log.info("%s %s: removed the outputs of its previous run (%s): they no longer follow "
                 "from the night's inputs", night, stage.name, ", ".join(removed))
    return removed


def _forget(record: dict | None, archive: Archive) -> list[str]:
    """Remove the outputs ``record`` names (a record checked by prov.check_record)."""
    removed = []
    for old in (record or {}).get("outputs", []):
        path = archive.root / old["path"]
        if path.is_file():
            path.unlink()
            removed.append(old["path"])
    return removed


def run_stage(stage: Stage, archive: Archive, night: str, *, force: bool = False,
              out: Archive | None = None, record: bool = True, executor=None,
              progress: Callable[[str, str, int, int], None] | None = None,
              dispatched: Callable[[], None] | None = None,
              outputs_ready: Callable[[], None] | None = None,
              upstream_checked: bool = False,
              hashes: HashPrefetch | None = None) -> RunResult:
    """Run ``stage`` on ``night`` unless its outputs are current (or ``force``).

    ``out`` redirects the outputs (and the record) to another archive root: ``audit`` uses it to
    re-run into a temporary folder. A partitioned stage's units run on ``executor`` (serial by
    default) and ``progress(night, stage, done, total)`` is called as they finish;
    ``dispatched()`` once they are all sent, when this thread only waits for the workers;
    ``outputs_ready()`` once the outputs are written, before the record (which may wait for
    the inputs' hashes): stages that read them may start.
    ``upstream_checked``: the stages that make this one's inputs have just been run (or found
    current) by the caller, so :func:`check_producers_current` has nothing to find.
    ``hashes``: the input hashes under way for the stages run beside this one (the night
    pipeline's, shared by a night's stages); by default, this run's own.

    Raises
    ------
    CannotRun
        The night lacks what the stage needs and no stage makes: a second station
        (:class:`NeedsTwoStations`), a prerequisite (:class:`MissingPrerequisite`), or what the
        stage itself finds missing (a star catalog). Outputs of an earlier run and their
        record are removed first (:func:`forget_outputs`).
    MissingInput
        A required input that a stage makes is absent: run that stage first.
    """
    archive.night_dir(night)
    run = _StageRun(stage, archive, night, out, executor)
    if out is None and not upstream_checked:
        check_producers_current(stage, archive, night)
    run.find_inputs()
    may_skip = not force and run.may_skip()
    # Only a record of this version and these parameters can show the stage current, and only
    # by its inputs' hashes. Otherwise it runs whatever they hash to: they are hashed while it
    # runs (on a cluster, by workers with nothing else to do) for the record written after.
    run.hashing = (hashes if hashes is not None else HashPrefetch()).start(
        stage, archive, night, executor, run.refs, background=not may_skip)
    if may_skip and (skipped := run.skip_if_current()) is not None:
        return skipped
    unit_times = run.execute(progress, dispatched)
    written = run.settle_outputs(outputs_ready)
    inputs = run.final_inputs()
    finished = time.time()
    if record:
        run.write_record(inputs, written, finished)
    prov.flush_hash_state()
    log.info("%s %s: ran in %.2f s, %d outputs", night, stage.name, finished - run.started,
             len(written))
    return RunResult(stage.name, night, "ran", written, finished - run.started,
                     unit_times=unit_times, warnings=list(run.io.warnings))


class _StageRun:
    """One run of a stage on a night, step by step (:func:`run_stage` says the order): what it
    found (the previous record, the inputs and their identities) and decided so far."""

    def __init__(self, stage: Stage, archive: Archive, night: str, out: Archive | None,
                 executor) -> None:
        self.stage, self.archive, self.night, self.out = stage, archive, night, out
        self.executor = executor
        self.started = time.time()
        self.target = out or archive
        self.params = stage_params(stage)
        self.hashing = None  # the PendingHashes of the inputs, while they are under way
        self.planned: tuple | None = None  # (the units,) when planned while hashes came in
        self.inputs: list[dict] | None = None  # the inputs' records, once known
        self.listed: list[dict] | None = None  # ... listed while the units ran

    def find_inputs(self) -> None:
        """The previous record and the inputs. A night that lacks what the stage needs stops
        it here, before anything is written, the outputs of an earlier run forgotten."""
        stage, night, target = self.stage, self.night, self.target
        # nothing of the stage's is written or removed through a link (an archive copied from
        # elsewhere could make its folder point anywhere)
        target.refuse_links(target.stage_dir(night, stage.name))
        self.io = ArchiveIO(stage, self.archive, night, out=target)
        self.rec_path = target.provenance_path(night, stage.name)
        # its paths checked before anything: only files of this stage's folder are ever removed
        self.previous = read_stage_record(stage, target, night)
        try:
            if stage.needs_stereo and (problem := stereo_problem(self.archive, night)):
                raise NeedsTwoStations(problem)
            self.refs = input_refs(stage, self.archive, night)
        except CannotRun:
            if self.out is None:
                forget_outputs(stage, self.archive, night)
            raise
        self.seen = input_identities(self.refs, self.archive)

    def may_skip(self) -> bool:
        """Whether the previous record is of this version and these parameters (of the
        archive itself: a run into another root always runs)."""
        return (self.out is None and self.previous is not None
                and self.previous.get("stage_version") == self.stage.version
                and self.previous.get("params") == self.params)

    def skip_if_current(self) -> RunResult | None:
        """The result of a stage found current by its inputs' hashes; None if it must run."""
        if self.hashing is not None:
            # New inputs, so the stage will almost surely run: plan its units (calibrate
            # reads every frame header) while the workers hash, not with them idle after.
            try:
                _read_headers(self.io)
                self.planned = (self.stage.units(self.io),)
            except Exception:  # noqa: BLE001 - met again, with its message, if the stage runs
                self.planned = None
            self.hashing.wait()
            self.hashing = None
        self.inputs = input_records(self.stage, self.archive, self.night, self.refs)
        current, why = is_current(self.previous, self.stage, self.params, self.inputs,
                                  self.archive)
        if not current:
            return None
        prov.flush_hash_state()  # the hashes it took: the next run reads no file again
        log.info("%s %s: skipped (%s)", self.night, self.stage.name, why)
        return RunResult(self.stage.name, self.night, "skipped", reason=why,
                         warnings=list(self.previous.get("warnings", [])))

    def execute(self, progress, dispatched) -> list[tuple[str, float, int]]:
        """Run the stage, its record removed first; the times of the units it ran."""
        stage, io = self.stage, self.io
        self.rec_path.unlink(missing_ok=True)
        _sweep_temporaries(stage, self.target, self.night)

        def sent() -> None:
            if dispatched is not None:
                dispatched()
            # With no hash to wait for, the record's inputs are listed while the workers run
            # the units rather than after them (~0.2 ms a file: the report reads every frame).
            if self.inputs is None and self.hashing is None:
                self.listed = input_records(stage, self.archive, self.night, self.refs)

        # (on an error, hashes under way finish and are released by their own thread)
        try:
            units = self.planned[0] if self.planned is not None else stage.units(io)
            if units is None:
                stage.run_night(io)
                return []
            return run_units(stage, io, units, self.params, self.seen,
                             self.executor or SerialExecutor(), progress, sent)
        except CannotRun:  # the stage found what the night lacks (a star catalog)
            if self.out is None:
                for ref in io.written:
                    ref.path.unlink(missing_ok=True)
                _forget(self.previous, self.target)  # its record went before the run
            raise

    def settle_outputs(self, outputs_ready) -> list[DataRef]:
        """Make the outputs durable and remove those of the previous run not written again;
        then ``outputs_ready()``. Returns the outputs, sorted."""
        written = sorted(set(self.io.written))
        sync_files(r.path for r in written)  # before anything vouches for them
        if self.previous is not None and self.out is None:
            keep = {self.target.relative(r.path) for r in written}
            for old in self.previous.get("outputs", []):
                if old["path"] not in keep:
                    (self.target.root / old["path"]).unlink(missing_ok=True)
        if outputs_ready is not None:
            outputs_ready()
        return written

    def final_inputs(self) -> list[dict]:
        """The records of the inputs the stage read, once their hashes are known.

        Raises
        ------
        ContractError
            An input changed or vanished while the stage ran: no record may vouch for it.
        """
        inputs = self.inputs
        if inputs is None:
            if self.hashing is not None:
                self.hashing.wait()
            inputs = (self.listed if self.listed is not None
                      else input_records(self.stage, self.archive, self.night, self.refs))
        changed = [p for p, ident in input_identities(self.refs, self.archive).items()
                   if self.seen.get(p) != ident]
        if changed:
            raise ContractError(f"stage {self.stage.name}: input {changed[0]} changed or "
                                f"vanished while the stage ran ({len(changed)} inputs); no "
                                "record written, run it again")
        return inputs

    def write_record(self, inputs: list[dict], written: list[DataRef], finished: float) -> None:
        """The provenance record, written last: it vouches for the outputs."""
        stage, io, root = self.stage, self.io, self.target.root
        prov.write_record(self.rec_path, {
            "format": prov.RECORD_FORMAT, "stage": stage.name, "stage_version": stage.version,
            "night": self.night, "params": self.params, "inputs": inputs,
            "external_inputs": [io.external[k] for k in sorted(io.external)],
            "warnings": list(io.warnings),
            "outputs": sorted((prov.file_record(root, r.artifact, r.id, r.path)
                               for r in written), key=lambda r: (r["artifact"], r["path"])),
            "git": prov.git_state(), "packages": prov.package_versions(), "host": prov.host(),
            "started_utc": _iso(self.started), "finished_utc": _iso(finished),
        })


def _read_headers(io: ArchiveIO) -> None:
    """Parse the headers of the stage's input frames into this process's cache, while the
    workers hash them: every stage that takes frames reads their headers (pair, catalog,
    calibrate's plan), and the first of them would do it with the workers idle."""
    for key, conn in io.stage.inputs.items():
        if get_artifact(conn.artifact).storage != "fits":
            continue
        for ref in io.refs(key):
            # a bad frame: the stage meets it again and says what is wrong
            with contextlib.suppress(FrameError, OSError, ContractError):
                io.read_header(ref).t_mid  # noqa: B018 - computed once, kept with the header


def _sweep_temporaries(stage: Stage, target: Archive, night: str) -> None:
    """Remove temporary files a killed run of this stage left behind (never real outputs)."""
    patterns = {f"{night}/{stage.name}/**/.*.tmp"}
    for conn in stage.outputs.values():
        template = artifact_pattern(conn.artifact, night)
        patterns.add(str(PurePosixPath(template).parent / ".*.tmp"))
    for pattern in sorted(patterns):
        for tmp in target.root.glob(pattern):
            tmp.unlink(missing_ok=True)


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1e3):03d}Z"
