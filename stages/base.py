"""The stage framework: what a stage declares, and the I/O interface it is given.

A stage is three small pieces, as LSST's PipelineTask is: its connections (the artifact types it
reads and writes), its config (typed parameters, the paper's defaults, each with a doc) and the
algorithm. The algorithm lives in pure functions (in-memory tables and images in, tables out;
the per-frame and per-pair ones in ``algorithms/``); :meth:`Stage.run_night` (or
:meth:`Stage.run_unit` and :meth:`Stage.merge`) is the thin wrapper that gets inputs through a
:class:`StageIO`, calls them, and puts outputs. The runner (``pipelines.runner``) owns every
path, every read cache (:meth:`StageIO.table`), the provenance record and the skip decision.
"""

from __future__ import annotations

import dataclasses
import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

from algorithms.params import param
from schemas import DataRef, NightManifest, get_artifact, validate_id
from schemas.errors import ContractError

__all__ = ["Connection", "Stage", "StageIO", "STAGES", "register_stage", "param",
           "StageDeclarationError", "EmptyConfig", "CannotRun"]


class StageDeclarationError(ContractError):
    """A stage's declaration is wrong; the message says what to fix."""


class CannotRun(ContractError):
    """The night lacks something no stage makes, which this stage needs: a second station
    (:attr:`Stage.needs_stereo`), a required prerequisite input (element sets), a star catalog.

    The message says what is missing and how to give it. The night pipeline records the stage
    as not run and goes on with the stages that do not need its outputs; a stage that reads
    them as an optional input runs without them.
    """


@dataclass(frozen=True)
class Connection:
    """One input or output of a stage.

    Parameters
    ----------
    artifact : str
        A registered artifact type (see ``schemas.definitions``).
    doc : str
        What the stage uses it for.
    prerequisite : bool
        Made outside the pipeline (the manifest, element sets, a catalog answer).
    optional : bool
        An input that may be absent from the archive.
    needs_producer : bool
        For an optional input that a stage makes: optional only when that stage ran and
        wrote none (a region with too few stars has no reference stars); when it could not
        run at all (:class:`CannotRun`), the night pipeline does not run this stage either.
        By default a stage runs without the outputs of a stage that could not run (the
        report without predictions).
    missing : str
        For a prerequisite that is not optional: what the night lacks without it and how to
        give it, e.g. ``"no element sets: put a TLE file at {path}"`` (``{night}`` and
        ``{path}``, where the archive looked, are filled in). The stage is then not run
        (:class:`CannotRun`) and the night goes on; without it the night fails with the
        generic message.
    """

    artifact: str
    doc: str = ""
    prerequisite: bool = False
    optional: bool = False
    missing: str = ""
    needs_producer: bool = False


@dataclass(frozen=True)
class EmptyConfig:
    """A stage without parameters."""


class StageIO(ABC):
    """What a running stage may touch: its declared inputs and outputs, nothing else."""

    night: str
    log: logging.Logger

    @abstractmethod
    def refs(self, connection: str, **data_id: str) -> list[DataRef]:
        """Existing instances of an input connection for this night, sorted."""

    @abstractmethod
    def read(self, ref: DataRef) -> Any:
        """Read one input instance (validated against its schema)."""

    @abstractmethod
    def depend(self, path: Any) -> None:
        """Record a file the stage read that is not a declared artifact (e.g. a catalog file
        named in the manifest): its hash goes into provenance, and a change re-runs the stage."""

    @abstractmethod
    def read_header(self, ref: DataRef) -> Any:
        """Read only the validated header of a raw frame (no pixels decompressed)."""

    @abstractmethod
    def write(self, connection: str, data: Any, **data_id: str) -> DataRef:
        """Write one output instance atomically; ``night`` is filled in."""

    def cache_path(self, kind: str, key: str, suffix: str = "") -> Any:
        """A path for a content-keyed file kept between runs (see
        :meth:`schemas.Archive.cache_path`), or None where there is no cache."""
        return None

    def warn(self, message: str) -> None:
        """A finding about the night the user must see, not only the log (e.g. no element set
        comes near any field): the runner keeps it in the stage's provenance record and
        returns it with the run's result, and ``skyrange run`` prints it, also when a later
        run finds the stage current. Call it where outputs are written (``run_night``,
        ``merge``), not in ``run_unit``."""
        self.log.warning("%s", message)

    @property
    @abstractmethod
    def manifest(self) -> NightManifest:
        """The night manifest (only for stages that declare a ``night_manifest`` input)."""

    def read_one(self, connection: str, **data_id: str) -> Any:
        """Read the single instance of an input connection (e.g. a per-night table)."""
        return self.read(self._one(connection, data_id))

    def table(self, connection: str, **data_id: str) -> Any:
        """The single instance of a table input as a pandas DataFrame, or None when the
        archive holds none (an optional input).

        The units of a partitioned stage each need a few rows of the night's tables (a pair's
        candidates, a frame's calibration): converting the table once, not once per unit,
        is the point. The frame is shared between callers: read it, do not change it.
        """
        refs = self.refs(connection, **data_id)
        if not refs:
            return None
        return self.read(self._one(connection, data_id, refs)).to_pandas()

    def rows(self, connection: str, column: str, value: Any, **data_id: str) -> Any:
        """The rows of :meth:`table` with ``column == value``, in table order (as a boolean
        mask gives them); an empty frame when none matches. The table must exist."""
        frame = self.table(connection, **data_id)
        if frame is None:
            raise ContractError(f"stage input {connection!r}: no instance for "
                                f"{data_id or 'the night'}")
        return frame[frame[column] == value]

    def _one(self, connection: str, data_id: dict, refs: list[DataRef] | None = None
             ) -> DataRef:
        refs = self.refs(connection, **data_id) if refs is None else refs
        if len(refs) != 1:
            raise ContractError(f"stage input {connection!r}: expected one instance for "
                                f"{data_id or 'the night'}, found {len(refs)}")
        return refs[0]


class Stage:
    """Base class of every stage. Subclasses declare, at class level:

    ``name`` (slug, also the stage's folder in a night), ``version`` (bump it when outputs
    change for the same inputs), ``inputs`` and ``outputs`` (name -> :class:`Connection`),
    ``Config`` (a frozen dataclass whose fields use :func:`param`), ``needs_stereo`` when it
    works on stereo pairs and ``on_demand`` when a night's run does not start it.
    """

    name: ClassVar[str]
    version: ClassVar[str]
    inputs: ClassVar[dict[str, Connection]] = {}
    outputs: ClassVar[dict[str, Connection]] = {}
    Config: ClassVar[type] = EmptyConfig
    #: The stage works on stereo pairs: it needs two stations in the night manifest. On a
    #: night of one station the runner does not run it (:class:`CannotRun` naming the station
    #: there is), and the night goes on with the stages of one station.
    needs_stereo: ClassVar[bool] = False
    #: Run only when asked for (``skyrange run NIGHT --stage NAME``): a night's run leaves
    #: it out until it has run on that night, then keeps it current like the others. For work
    #: a night does not need every time (the focal calibration, made once per camera).
    on_demand: ClassVar[bool] = False

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if cls.__dict__.get("abstract", False):
            return
        where = f"stage class {cls.__qualname__}"
        for attr in ("name", "version"):
            if not isinstance(getattr(cls, attr, None), str):
                raise StageDeclarationError(f"{where}: set the class attribute {attr!r} (a str)")
        try:
            validate_id(cls.name, "stage name")
        except ValueError as exc:
            raise StageDeclarationError(f"{where}: {exc}") from None
        if not cls.outputs:
            raise StageDeclarationError(f"{where}: declare at least one output")
        for kind in ("inputs", "outputs"):
            for key, conn in getattr(cls, kind).items():
                if not isinstance(conn, Connection):
                    raise StageDeclarationError(
                        f"{where}: {kind}[{key!r}] must be a Connection(artifact=...)")
                try:
                    get_artifact(conn.artifact)
                except ContractError as exc:
                    raise StageDeclarationError(f"{where}: {kind}[{key!r}]: {exc}") from None
                if conn.missing and (kind == "outputs" or not conn.prerequisite
                                     or conn.optional):
                    raise StageDeclarationError(
                        f"{where}: {kind}[{key!r}]: 'missing' is for a required prerequisite "
                        "input (made outside the pipeline); a missing input that a stage "
                        "makes is reported with the stage to run")
                if conn.needs_producer and not (kind == "inputs" and conn.optional):
                    raise StageDeclarationError(
                        f"{where}: {kind}[{key!r}]: needs_producer is for an optional input "
                        "(a required one always needs its producer)")
        for flag in ("needs_stereo", "on_demand"):
            if not isinstance(getattr(cls, flag), bool):
                raise StageDeclarationError(f"{where}: {flag} must be True or False")
        both = set(cls.inputs) & set(cls.outputs)
        if both:
            raise StageDeclarationError(f"{where}: connection names used twice: {sorted(both)}")
        if not (dataclasses.is_dataclass(cls.Config) and cls.Config.__dataclass_params__.frozen):
            raise StageDeclarationError(f"{where}: Config must be a frozen dataclass")
        if cls.run_night is Stage.run_night and cls.run_unit is Stage.run_unit:
            raise StageDeclarationError(f"{where}: override run_night, or units, run_unit and "
                                        "merge")

    def __init__(self, config: Any = None):
        self.config = config if config is not None else self.Config()
        if not isinstance(self.config, self.Config):
            raise StageDeclarationError(
                f"stage {self.name}: config must be a {self.Config.__name__}, "
                f"got {type(self.config).__name__}")

    def run_night(self, io: StageIO) -> None:
        """Read inputs through ``io``, compute, write every output through ``io``.

        Either override this, or split the night into independent units: :meth:`units`,
        :meth:`run_unit` and :meth:`merge`. This default runs the units one after the other;
        the runner runs them in parallel (dask) and resumes a killed run from finished units.
        """
        units = self.units(io)
        if units is None:
            raise StageDeclarationError(f"stage {self.name}: override run_night, or units, "
                                        "run_unit and merge")
        self.merge(io, [(unit, self.run_unit(io, unit)) for unit in units])

    # -- partitioned stages -----------------------------------------------------------------
    def units(self, io: StageIO) -> list[str] | None:
        """Independent pieces of the night's work (pairs, runs of frames), or None.

        Each unit is computed by :meth:`run_unit` from the stage's inputs alone, possibly in
        another process; its result must depend only on the inputs, the config and the unit.
        """
        return None

    def run_unit(self, io: StageIO, unit: str) -> dict[str, Any]:
        """Compute one unit: read through ``io`` (never write) and return picklable results,
        by default a DataFrame per output connection."""
        raise NotImplementedError

    #: what one item of work is, for benchmarks: "pair" or "frame"
    unit_kind: str = "pair"

    def unit_items(self, unit: str, result: dict[str, Any]) -> int:
        """How many items (:attr:`unit_kind`) a unit's result covers; one by default."""
        return 1

    def unit_cost(self, unit: str) -> float:
        """Relative cost of a unit, known before it runs (e.g. the frames in a run): the
        runner sends the dearest first, so that workers finish together. Equal by default."""
        return 1.0

    def merge(self, io: StageIO, results: list[tuple[str, dict[str, Any]]]) -> None:
        """Write the outputs from every unit's results (given sorted by unit).

        The default concatenates, per output connection, the units' DataFrames and writes
        one per-night table; the writer sorts it, so the bytes do not depend on how the units
        were scheduled.
        """
        import pandas as pd

        for key in self.outputs:
            frames = [r[key] for _, r in results if key in r and len(r[key])]
            if frames:
                io.write(key, pd.concat(frames, ignore_index=True))
            else:
                columns = get_artifact(self.outputs[key].artifact).schema.names
                io.write(key, pd.DataFrame(columns=columns))

    # -- description ----------------------------------------------------------------------
    @classmethod
    def params(cls) -> list[dict[str, Any]]:
        """Each parameter: name, type, default, doc."""
        out = []
        for f in dataclasses.fields(cls.Config):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            out.append({"name": f.name, "type": getattr(f.type, "__name__", str(f.type)),
                        "default": default, "doc": f.metadata.get("doc", "")})
        return out

    @classmethod
    def config_from(cls, values: dict[str, Any]) -> Any:
        """Build a Config from a dict (as recorded in provenance), refusing unknown keys."""
        names = {f.name for f in dataclasses.fields(cls.Config)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise StageDeclarationError(f"stage {cls.name}: unknown parameters {unknown}; "
                                        f"known: {sorted(names)}")
        return cls.Config(**values)


STAGES: dict[str, type[Stage]] = {}


def register_stage(cls: type[Stage]) -> type[Stage]:
    """Class decorator: make a stage known to the CLI and the night pipeline."""
    if cls.name in STAGES and STAGES[cls.name] is not cls:
        raise StageDeclarationError(f"two stages are named {cls.name!r}: "
                                    f"{STAGES[cls.name].__qualname__} and {cls.__qualname__}")
    STAGES[cls.name] = cls
    return cls
