"""The ``catalog`` stage (:mod:`.stage`, registered on import): the reference stars of every
sky region of a night (Sec. 4.2). Catalog access (the local catalog file and its region
queries, the importers, the providers: local file, embedded Gaia DR3, VizieR and the archive
cache of its answers) and the pure selection are :mod:`algorithms.catalog`. The focal
calibration from star pairs (Sec. 3.2) is :mod:`stages.focal`.
"""

from .stage import CatalogConfig, CatalogStage, NoCatalog

__all__ = ["CatalogConfig", "CatalogStage", "NoCatalog"]
