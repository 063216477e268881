"""What a stage reads and writes in the archive: its inputs found by their declarations, the
folders its outputs may be in, and the :class:`~stages.base.StageIO` the runner gives it
(:class:`ArchiveIO`; :class:`ReadOnlyIO` for a unit of a partitioned stage)."""

from __future__ import annotations

import functools
import logging
from pathlib import Path, PurePosixPath
from typing import Any

from schemas import (
    Archive,
    DataRef,
    FrameError,
    NightManifest,
    get_artifact,
    read_artifact,
    read_raw_header,
    sha256_file,
    write_artifact,
)
from schemas.errors import ContractError
from stages.base import STAGES, CannotRun, Stage, StageIO

from .graph import producers

__all__ = ["MissingInput", "MissingPrerequisite", "input_refs", "artifact_pattern", "output_dirs",
           "ArchiveIO", "ReadOnlyIO", "external_record"]


class MissingInput(ContractError):
    """A required input of a stage is not in the archive."""


class MissingPrerequisite(MissingInput, CannotRun):
    """A required input made outside the pipeline (element sets) is missing, and its
    declaration says how to give it (:attr:`Connection.missing`): the stage is not run."""


def input_refs(stage: Stage | type[Stage], archive: Archive, night: str) -> dict[str, list]:
    """Every existing instance of each declared input, for this night.

    Raises
    ------
    MissingPrerequisite
        A required input made outside the pipeline whose declaration says how to give it
        (:attr:`Connection.missing`) is absent: the stage cannot run on this night.
    MissingInput
        Any other required input is absent (the message names the stage that makes it).
    """
    out = {}
    for key, conn in stage.inputs.items():
        refs = archive.find(conn.artifact, night=night)
        if not refs and not conn.optional:
            looked = archive.root / artifact_pattern(conn.artifact, night)
            if conn.prerequisite and conn.missing:
                raise MissingPrerequisite(f"night {night}: " + conn.missing.format(
                    night=night, path=looked))
            producer = producers().get(conn.artifact)
            hint = (f"run stage {producer!r} first" if producer
                    else "it is made outside the pipeline (simulate, ingest or capture)")
            raise MissingInput(f"stage {stage.name}: input {key!r} ({conn.artifact}) has no "
                               f"instance for night {night} (looked for {looked}); {hint}")
        out[key] = refs
    return out


def artifact_pattern(artifact: str, night: str) -> str:
    """The path template of ``artifact`` on ``night``, each other field a glob ``*``."""
    return get_artifact(artifact).template.format_map(_Glob(night=night))


class _Glob(dict):
    def __missing__(self, key: str) -> str:
        return "*"


def output_dirs(stage: Stage | type[Stage] | str, archive: Archive, night: str) -> list[Path]:
    """The folders a stage's record may name outputs in: its own folder, and the folder of
    each output it declares (a stage named otherwise may write another's artifact type), never
    the night's folder itself. A stage not known here (a name): its own folder only."""
    cls = STAGES.get(stage) if isinstance(stage, str) else stage
    name = stage if isinstance(stage, str) else stage.name
    dirs = [archive.stage_dir(night, name)]
    for conn in (cls.outputs.values() if cls is not None else ()):
        head = get_artifact(conn.artifact).template.replace("{night}", night).split("{", 1)[0]
        folder = PurePosixPath(head) if head.endswith("/") else PurePosixPath(head).parent
        if len(folder.parts) >= 2 and folder.parts[0] == night and ".." not in folder.parts:
            dirs.append(archive.root / folder)
    return sorted(set(dirs))


def _check_frame_ids(ref: DataRef, header: Any) -> Any:
    """A raw frame's STATION and FRAMEID must be those of its archive path."""
    ids = ref.id
    if header.station != ids.get("station") or header.frame_id != ids.get("frame"):
        raise FrameError(ref.path, f"header says station {header.station!r} frame "
                                   f"{header.frame_id!r}, the archive path says "
                                   f"{ids.get('station')!r} {ids.get('frame')!r}")
    return header


class ArchiveIO(StageIO):
    """The StageIO the runner gives a stage: reads from ``archive``, writes to ``out``."""

    def __init__(self, stage: Stage, archive: Archive, night: str, out: Archive | None = None):
        self.stage = stage
        self.archive = archive
        self.out = out or archive
        self.night = night
        self.log = logging.getLogger(f"skyrange.stage.{stage.name}")
        self.written: list[DataRef] = []
        self.external: dict[str, dict] = {}
        self.warnings: list[str] = []
        self._manifest: NightManifest | None = None

    def cache_path(self, kind: str, key: str, suffix: str = ""):
        return self.archive.cache_path(kind, key, suffix)

    def _conn(self, kind: str, key: str):
        table = getattr(self.stage, kind)
        if key not in table:
            raise ContractError(f"stage {self.stage.name}: {key!r} is not one of its declared "
                                f"{kind} ({', '.join(table) or 'none'}); declare it first")
        return table[key]

    def refs(self, connection: str, **data_id: str) -> list[DataRef]:
        conn = self._conn("inputs", connection)
        return self.archive.find(conn.artifact, night=self.night, **data_id)

    def read(self, ref: DataRef) -> Any:
        if ref.artifact not in {c.artifact for c in self.stage.inputs.values()}:
            raise ContractError(f"stage {self.stage.name}: reads {ref.artifact}, which it does "
                                "not declare as an input")
        if get_artifact(ref.artifact).storage == "parquet":
            st = ref.path.stat()
            return _read_table_cached(ref.artifact, str(ref.path), st.st_mtime_ns, st.st_size)
        data = read_artifact(ref.artifact, ref.path)
        if ref.artifact == "raw_frame":
            _check_frame_ids(ref, data[1])
        return data

    def table(self, connection: str, **data_id: str) -> Any:
        key = self._table_key(connection, data_id)
        return None if key is None else _frame_cached(*key)

    def rows(self, connection: str, column: str, value: Any, **data_id: str) -> Any:
        key = self._table_key(connection, data_id)
        if key is None:
            return super().rows(connection, column, value, **data_id)  # (raises: no table)
        groups, empty = _groups_cached(*key, column)
        return groups.get(value, empty)

    def _table_key(self, connection: str, data_id: dict) -> tuple | None:
        """What names one version of a table input's file (artifact, path, time, size), the
        key of the per-process caches below; None when the archive holds no instance."""
        refs = self.refs(connection, **data_id)
        if not refs:
            return None
        ref = self._one(connection, data_id, refs)
        if get_artifact(ref.artifact).storage != "parquet":
            raise ContractError(f"stage {self.stage.name}: input {connection!r} "
                                f"({ref.artifact}) is not a table")
        st = ref.path.stat()
        return ref.artifact, str(ref.path), st.st_mtime_ns, st.st_size

    def depend(self, path: Any) -> None:
        record = external_record(self.archive, Path(path))
        self.external[record["path"]] = record

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        # the run's result carries it to the user (skyrange run prints it): not the console too
        self.log.info("%s %s: %s", self.night, self.stage.name, message)

    def read_header(self, ref: DataRef) -> Any:
        if get_artifact(ref.artifact).storage != "fits":
            raise ContractError(f"{ref.artifact} is not a FITS artifact: it has no header")
        if ref.artifact not in {c.artifact for c in self.stage.inputs.values()}:
            raise ContractError(f"stage {self.stage.name}: reads {ref.artifact}, which it does "
                                "not declare as an input")
        st = ref.path.stat()
        return _check_frame_ids(ref, _read_header_cached(str(ref.path), st.st_ino,
                                                         st.st_mtime_ns, st.st_size))

    def write(self, connection: str, data: Any, **data_id: str) -> DataRef:
        conn = self._conn("outputs", connection)
        ref = self.out.ref(conn.artifact, night=self.night, **data_id)
        # made durable all at once when the stage has written everything (run_stage)
        write_artifact(conn.artifact, data, ref.path, durable=False)
        self.written.append(ref)
        return ref

    @property
    def manifest(self) -> NightManifest:
        if self._manifest is None:
            if "night_manifest" not in {c.artifact for c in self.stage.inputs.values()}:
                raise ContractError(f"stage {self.stage.name}: uses the night manifest; declare "
                                    "Connection('night_manifest', prerequisite=True) as an input")
            path = self.archive.path("night_manifest", night=self.night)
            st = path.stat()
            self._manifest = _manifest_cached(str(self.archive.root), self.night, st.st_ino,
                                              st.st_mtime_ns, st.st_size)
        return self._manifest


@functools.lru_cache(maxsize=64)
def _manifest_cached(root: str, night: str, inode: int, mtime_ns: int,
                     size: int) -> NightManifest:
    """A night's manifest is parsed once per process (each batch of units has a StageIO of
    its own: a pair's unit read night.toml afresh, 0.4 s over the paper night's stages); the
    key changes with any rewrite, and :class:`~schemas.NightManifest` is frozen."""
    return Archive(root).manifest(night)


@functools.lru_cache(maxsize=16384)
def _read_header_cached(path: str, inode: int, mtime_ns: int, size: int) -> Any:
    """A frame's header is parsed once per process (catalog, pair, calibrate and predict all
    read it; astropy takes ~3 ms a header). The key changes with any rewrite of the file;
    :class:`~schemas.FrameHeader` is frozen, so sharing it is safe."""
    return read_raw_header(path)


@functools.lru_cache(maxsize=16)
def _read_table_cached(artifact: str, path: str, mtime_ns: int, size: int) -> Any:
    """Per-night tables that every unit of a stage reads (calibrations, star matches) are read
    once per worker process; the key includes the file's time and size, so a rewritten file is
    read again. Arrow tables are immutable, so sharing them is safe."""
    return read_artifact(artifact, path)


# The units of a partitioned stage run in worker processes, each given its own ReadOnlyIO (one
# per batch of units, often a single unit): a cache held by the IO object would convert the
# night's table again for every unit, which costs more than the unit itself on a night of
# hundreds of pairs. So the DataFrames, and their groupings by a column, are cached per
# process, next to the Arrow tables they come from, keyed by the file's path, time and size
# (a rewritten file is read again). lru_cache is safe under threads: two threads missing
# together each compute their own value, and the entry they leave is one of them.
@functools.lru_cache(maxsize=16)
def _frame_cached(artifact: str, path: str, mtime_ns: int, size: int) -> Any:
    """A per-night table as a pandas DataFrame, converted once per process; callers share it
    and do not change it."""
    return _read_table_cached(artifact, path, mtime_ns, size).to_pandas()


@functools.lru_cache(maxsize=16)
def _groups_cached(artifact: str, path: str, mtime_ns: int, size: int, column: str) -> tuple:
    """({value: the rows with ``column == value``, in table order}, the table's empty frame),
    grouped once per process and table version: a unit looks its rows up, it does not scan
    the night's table."""
    frame = _frame_cached(artifact, path, mtime_ns, size)
    return dict(tuple(frame.groupby(column, sort=False))), frame.iloc[:0]


def external_record(archive: Archive, path: Path) -> dict:
    """A file outside the declared artifacts: path (relative to the root when inside), hash."""
    resolved = path.resolve()
    try:
        shown = resolved.relative_to(archive.root.resolve()).as_posix()
    except ValueError:
        shown = str(resolved)
    return {"path": shown, "sha256": sha256_file(resolved), "size": resolved.stat().st_size}


class ReadOnlyIO(ArchiveIO):
    """What a unit sees: the stage's inputs; writing is the merge's job."""

    def write(self, connection: str, data: Any, **data_id: str) -> DataRef:
        raise ContractError(f"stage {self.stage.name}: run_unit must return its results, "
                            "not write them (merge writes the outputs)")

    def depend(self, path: Any) -> None:
        raise ContractError(f"stage {self.stage.name}: declare extra files in units() or "
                            "merge(), which run in the driver, not in run_unit")

    def warn(self, message: str) -> None:
        raise ContractError(f"stage {self.stage.name}: warn in merge(), which runs in the "
                            "driver, not in run_unit (return what merge needs to say it)")
