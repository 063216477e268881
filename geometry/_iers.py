"""Offline configuration of astropy's Earth-orientation (IERS) tables.

skyrange runs and tests offline. The bundled tables (``astropy-iers-data``: IERS-A
``finals2000A.all`` and IERS-B) cover the paper's night (2012-10-22/23) and years around it,
so astropy must never try to download a fresher table; times beyond the tables only warn
(degraded accuracy) instead of raising.

Parsing the bundled text tables takes 1.5-2 s, in every process that transforms coordinates
(each dask worker, each CLI call). The parsed table is kept in a cache file keyed by the astropy
and astropy-iers-data versions, and loaded from there in a few milliseconds.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import pickle
import tempfile
from pathlib import Path

from astropy.utils import iers

__all__ = ["configure_offline", "cache_dir"]

_done = False


def cache_dir() -> Path:
    """``$SKYRANGE_CACHE``, else ``$XDG_CACHE_HOME/skyrange``, else ``~/.cache/skyrange``."""
    if os.environ.get("SKYRANGE_CACHE"):
        return Path(os.environ["SKYRANGE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "skyrange"


def _cache_file() -> Path:
    versions = "-".join(importlib.metadata.version(p) for p in ("astropy", "astropy-iers-data"))
    return cache_dir() / f"iers-auto-{versions}.pkl"


def _load_table():
    path = _cache_file()
    try:
        with open(path, "rb") as fh:
            table = pickle.load(fh)
        if isinstance(table, iers.IERS_Auto):
            return table
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
        pass
    table = iers.IERS_Auto.open()
    with contextlib.suppress(OSError):  # a read-only home only costs the parse next time
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(table, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
    return table


def configure_offline() -> None:
    """Make astropy use the bundled IERS tables only (no download, no age check), loaded
    from the cache file when there is one. Idempotent; run by ``import geometry``."""
    global _done
    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    iers.conf.iers_degraded_accuracy = "warn"
    if not _done:
        _done = True
        iers.earth_orientation_table.set(_load_table())
