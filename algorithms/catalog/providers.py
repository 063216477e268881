"""Star catalog providers behind one interface (Sec. 4.2).

A :class:`CatalogProvider` answers a :class:`~algorithms.catalog.query.CatalogQuery` with a
table in the catalog columns, sorted by ``star_id``. Providers:

- :class:`LocalProvider`: a local catalog file (:class:`~algorithms.catalog.local.LocalCatalog`;
  the simulator's ``stars.parquet`` is one);
- :class:`OnlineProvider`: a catalog asked over the network, whose raw answers (catalog epoch)
  can be cached: :class:`~algorithms.catalog.vizier.VizierProvider`, wrapped in a
  :class:`~algorithms.catalog.answers.CachedProvider` (the archive cache of online answers);
- :class:`~algorithms.catalog.embedded.EmbeddedProvider`: the all-sky default.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from pathlib import Path

import pandas as pd

from .local import LocalCatalog
from .query import CatalogQuery, select_answer

__all__ = ["CatalogProvider", "LocalProvider", "OnlineProvider"]


class CatalogProvider(ABC):
    """Answers a :class:`CatalogQuery` with a table of :data:`COLUMNS`.

    ``id`` names the provider and its table (``local:stars.parquet``,
    ``vizier:I/259/tyc2``); it goes into the cache key and the stage's status table.
    """

    id: str

    @abstractmethod
    def query(self, query: CatalogQuery) -> pd.DataFrame:
        """Stars of the region within the magnitude range, moved to the query's epoch where
        they have a proper motion, sorted by ``star_id``."""

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release files or connections (default: nothing)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalProvider(CatalogProvider):
    """A local catalog file (Parquet, banded layout or any file in the catalog schema).

    Raises
    ------
    CatalogError
        The file is missing or lacks a column (at opening), or holds NaN coordinates in the
        rows a query reads; the message names the file and the column.
    """

    def __init__(self, path: str | os.PathLike, label: str | None = None):
        self.path = Path(path)
        self.catalog = LocalCatalog(self.path)
        self.id = f"local:{label or self.path.name}"

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        if query.shape == "box":
            df = self.catalog.query_box(query.ra_deg, query.dec_deg, query.width_deg,
                                        query.height_deg, mag_min=query.mag_min,
                                        mag_max=query.mag_max, epoch_jyear=query.epoch_jyear)
        else:
            df = self.catalog.query_cone(query.ra_deg, query.dec_deg, query.radius_deg,
                                         mag_min=query.mag_min, mag_max=query.mag_max,
                                         epoch_jyear=query.epoch_jyear)
        return df

    def close(self) -> None:
        self.catalog.close()


class OnlineProvider(CatalogProvider):
    """A provider whose raw answers (catalog epoch) can be cached: implement :meth:`fetch`."""

    #: Added to the region's size on each side when fetching, so that stars moved into the
    #: region by proper motion are not missed (1 arcsec/yr over 36 years).
    fetch_margin_deg: float = 0.01

    @abstractmethod
    def fetch(self, query: CatalogQuery) -> pd.DataFrame:
        """The catalog's stars around the region (a superset: at least the region widened by
        :attr:`fetch_margin_deg`), at the catalog's epoch, in :data:`COLUMNS`."""

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        return select_answer(self.fetch(query), query)
