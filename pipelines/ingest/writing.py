"""Writing the night: frames copied (hash checked) or written as contract FITS beside their
originals, the catalog organised, all in a hidden staging folder under a lock."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import shutil
import warnings
from pathlib import Path

import pyarrow.parquet as pq
from astropy.io import fits

from schemas import (
    Archive,
    ContractError,
    FrameError,
    atomic_write,
    sha256_file,
    validate_id,
    write_raw_frame,
)
from schemas.frames import (
    POINTING_KEYWORDS,
    REQUIRED_KEYWORDS,
    SENSOR_KEYWORDS,
    image_hdu,
    open_fits,
)

from ..frame_sources import contract_image
from .candidates import Candidate

__all__ = ["copy_checked", "write_frame", "staging", "ingest_catalog"]

# the contract's own keywords are written from the mapped header, never copied (the original
# file, kept beside the frame, still has them)
_CONTRACT_CARDS = (frozenset(REQUIRED_KEYWORDS) | frozenset(POINTING_KEYWORDS)
                   | frozenset(SENSOR_KEYWORDS) | {"REGION"})
_DROP_PREFIXES = ("NAXIS", "ZNAXIS", "ZTILE", "ZCMPTYPE", "ZNAME", "ZVAL", "ZBITPIX", "ZSIMPLE",
                  "ZEXTEND", "ZQUANTIZ", "ZDITHER", "ZPCOUNT", "ZGCOUNT", "TTYPE", "TFORM",
                  "TFIELDS")
_DROP_CARDS = ("SIMPLE", "BITPIX", "NAXIS", "EXTEND", "BZERO", "BSCALE", "XTENSION", "PCOUNT",
               "GCOUNT", "CHECKSUM", "DATASUM", "END")


def copy_checked(src: Path, dst: Path, digest: str) -> None:
    """Copy atomically and check that the copy has the source's hash."""
    h = hashlib.sha256()
    with open(src, "rb") as fin, atomic_write(dst) as fout:
        while chunk := fin.read(1 << 20):
            h.update(chunk)
            fout.write(chunk)
        if h.hexdigest() != digest:
            raise OSError(f"{src}: changed while being copied (hash mismatch)")
    if sha256_file(dst) != digest:
        dst.unlink(missing_ok=True)
        raise OSError(f"{dst}: the copy does not have the hash of {src}")


def _original_cards(header: fits.Header) -> fits.Header:
    """The file's own cards to keep after the contract's (structure and checksums dropped)."""
    out = fits.Header()
    for card in header.cards:
        key = card.keyword
        if key in _CONTRACT_CARDS or key in _DROP_CARDS or key.startswith(_DROP_PREFIXES):
            continue
        with contextlib.suppress(ValueError, fits.VerifyError):
            out.append(card.copy() if hasattr(card, "copy") else card, end=True)
    return out


def write_frame(c: Candidate, stage: Archive, night: str) -> None:
    """A candidate's raw frame in ``stage``: a contract frame copied byte for byte, any other
    written as a contract FITS (its own cards kept after the contract's) with the original
    file beside it."""
    h = c.mapped.header
    dst = stage.path("raw_frame", night=night, station=h.station, frame=h.frame_id)
    if c.kind == "contract":
        copy_checked(c.path, dst, c.digest)
        return
    if c.kind == "camera":
        from schemas.camera_files import read_camera_file

        image = read_camera_file(c.path).image
        extra = None
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with open_fits(c.path) as hdul:
                hdu = image_hdu(hdul, c.path)
                try:
                    data = hdu.data
                except Exception as exc:  # noqa: BLE001 - corrupt data of any kind
                    raise FrameError(c.path, f"corrupt image data: {exc}") from None
                image = contract_image(data, c.fmt, c.path)
                extra = _original_cards(hdu.header)
    name = c.path.name
    ext = "fits.fz" if name.lower().endswith(".fits.fz") else c.path.suffix.lower().lstrip(".")
    original = stage.path("raw_original", night=night, station=h.station, frame=h.frame_id,
                          ext=validate_id(ext, "extension"))
    copy_checked(c.path, original, c.digest)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fits.verify.VerifyWarning)  # long comments cut short
        write_raw_frame(dst, image, h, extra=extra)


@contextlib.contextmanager
def staging(archive: Archive, night: str):
    """A hidden folder beside the archive's nights where the night is built, under a lock;
    a killed ingest's leftovers are cleared by the next one."""
    archive.root.mkdir(parents=True, exist_ok=True)
    lock_path = archive.root / f".ingest-{night}.lock"
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ContractError(f"night {night}: another ingest of it is running") from None
        root = archive.root / f".ingest-{night}"
        if root.exists():
            shutil.rmtree(root)
        root.mkdir()
        try:
            yield Archive(root)
        finally:
            shutil.rmtree(root, ignore_errors=True)
            with contextlib.suppress(OSError):
                lock_path.unlink()


def ingest_catalog(src: Path, dst: Path) -> None:
    """A CSV with ra_deg, dec_deg, mag, or a Parquet catalog: validated, then organised."""
    from algorithms.catalog import conform_catalog, import_csv, write_catalog

    if src.suffix.lower() == ".csv":
        import_csv(src, dst)
    else:
        try:
            table = pq.read_table(src)
        except (OSError, ValueError) as exc:
            raise ContractError(f"--catalog {src}: not a readable Parquet file: {exc}") from None
        write_catalog(conform_catalog(table, src), dst)
