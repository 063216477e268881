"""Offline configuration of astropy's Earth-orientation (IERS) tables.

skyrange runs and tests offline. The bundled tables (``astropy-iers-data``: IERS-A
``finals2000A.all`` and IERS-B) cover the paper's night (2012-10-22/23) and years around it,
so astropy must never try to download a fresher table; times beyond the tables only warn
(degraded accuracy) instead of raising.
"""

from astropy.utils import iers

__all__ = ["configure_offline"]


def configure_offline() -> None:
    """Make astropy use the bundled IERS tables only (no download, no age check).

    Idempotent; run by ``import geometry``.
    """
    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    iers.conf.iers_degraded_accuracy = "warn"
