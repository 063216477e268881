"""Finding the files under a folder and examining each: its header mapped to the contract, every
problem it has, and its row of the ingest log."""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from astropy.io import fits

from schemas import CAMERA_IMAGE_SUFFIXES, CAMERA_RAW_SUFFIXES, FrameError, StationFile, sha256_file
from schemas.frames import image_hdu, open_fits

from ..frame_sources import ImageFormat, MappedFrame, map_header

__all__ = ["FRAME_SUFFIXES", "CAMERA_SUFFIXES", "LOG_COLUMNS", "Candidate", "frame_kind",
           "walk_folder", "skipped_link", "examine", "reject", "log_table"]

FRAME_SUFFIXES = (".fits", ".fit", ".fts", ".fits.fz")
CAMERA_SUFFIXES = CAMERA_RAW_SUFFIXES + CAMERA_IMAGE_SUFFIXES
LOG_COLUMNS = ["source_path", "sha256", "station", "frame_id", "status", "reason", "kind",
               "region", "date_obs", "notes"]


@dataclass
class Candidate:
    """A file found: what it maps to, and its row of the ingest log."""

    path: Path
    digest: str
    kind: str  # contract, mapped, camera
    mapped: MappedFrame
    fmt: ImageFormat | None
    row: dict


def frame_kind(path: Path) -> str | None:
    """'fits', 'camera', or None for a file that is no frame (or hidden, or no file)."""
    name = path.name.lower()
    if not path.is_file() or name.startswith("."):
        return None
    if name.endswith(FRAME_SUFFIXES):
        return "fits"
    if name.endswith(CAMERA_SUFFIXES):
        return "camera"
    return None


def walk_folder(folder: Path) -> tuple[list[Path], list[tuple[Path, str]]]:
    """Every file under ``folder``, links followed once (a link to a folder already walked,
    a loop, is not), and the links not followed with the reason: dangling, or a loop."""
    files, skipped, seen = [], [], set()
    for root, dirs, names in os.walk(folder, followlinks=True):
        here = os.path.realpath(root)
        if here in seen:
            skipped.append((Path(root), "a link to a folder already searched (a loop, or two "
                                         "links to one folder): not followed again"))
            dirs[:] = []
            continue
        seen.add(here)
        dirs.sort()
        for name in sorted(names):
            path = Path(root) / name
            if path.is_symlink() and not path.exists():
                skipped.append((path, f"a dangling link (to {os.readlink(path)}): nothing to "
                                      "ingest"))
            else:
                files.append(path)
    return files, skipped


def skipped_link(path: Path, why: str) -> Candidate:
    """The log entry of a link not followed."""
    row = {c: None for c in LOG_COLUMNS}
    row.update(source_path=str(path), status="skipped", reason=why)
    return Candidate(path, "", "link", MappedFrame(None, [why], []), None, row)


def _fits_header(path: Path) -> fits.Header:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open_fits(path) as hdul:
            return image_hdu(hdul, path).header.copy()


def examine(path: Path, kind: str, folder: Path, stations: Sequence[StationFile],
            pointing) -> Candidate:
    """One file (``kind`` 'fits' or 'camera') mapped to the contract; whatever it holds, its
    problems are listed, never raised."""
    digest = sha256_file(path)
    row = {c: None for c in LOG_COLUMNS}
    row.update(source_path=str(path), sha256=digest, status="invalid")
    parts = path.relative_to(folder).parts[:-1]
    fmt = None
    try:
        if kind == "fits":
            header = _fits_header(path)
            mapped = map_header(header, path=path, folder_parts=parts, stations=stations,
                                pointing=pointing)
            fmt = mapped.fmt
            kind = "contract" if mapped.is_contract else "mapped"
        else:
            from schemas.camera_files import read_camera_file

            cam = read_camera_file(path)
            meta = {"camera_time": cam.camera_time, "exptime_s": cam.exptime_s,
                    "bayer_pattern": cam.bayer_pattern, "black_level_adu": cam.black_level_adu,
                    "white_level_adu": cam.white_level_adu, "model": cam.model,
                    "shape": tuple(cam.image.shape)}
            mapped = map_header({}, path=path, folder_parts=parts, stations=stations,
                                pointing=pointing, camera=meta)
    except FrameError as exc:
        mapped = MappedFrame(None, [exc.problem], [])
    except Exception as exc:  # noqa: BLE001 - no file content may stop the ingest
        mapped = MappedFrame(None, [f"not a readable frame: {type(exc).__name__}: {exc}"], [])
    if mapped.header is not None:
        h = mapped.header
        row.update(station=h.station, frame_id=h.frame_id, status="ingested", kind=kind,
                   date_obs=h.date_obs.utc.isot)
    else:
        row["reason"] = "\n".join(mapped.problems)  # one problem a line
    row["notes"] = "\n".join(mapped.notes) or None
    return Candidate(path, digest, kind, mapped, fmt, row)


def reject(c: Candidate, status: str, reason: str) -> None:
    """Refuse a candidate: ``reason`` joins its reasons, and it has no header any more."""
    c.row["status"] = status
    c.row["reason"] = reason if not c.row["reason"] else f"{c.row['reason']}\n{reason}"
    c.mapped.header = None


def log_table(cands: list[Candidate]) -> pd.DataFrame:
    """The ingest log: one row per candidate, in their order."""
    return pd.DataFrame([c.row for c in cands], columns=LOG_COLUMNS)
