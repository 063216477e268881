"""The archive cache of online catalog answers (Sec. 4.2).

A :class:`CachedProvider` wraps an online provider; answers are kept in an
:class:`AnswerCache` (in the archive: the ``catalog_answer`` artifact, one file per region,
one block of rows per query hash) so that reprocessing a night reads the cached answer and
needs no network. Offline, a query without a cached answer raises :class:`NoCachedAnswer`.

Online answers are cached as the catalog gives them (its epoch, with proper motions); moving
them to the night's epoch and the exact box test happen after the cache, in
:func:`~algorithms.catalog.query.select_answer`, so one cached answer serves any epoch.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable

import pandas as pd

from schemas.definitions import CATALOG_ANSWER

from .layout import COLUMNS
from .providers import CatalogProvider, OnlineProvider
from .query import CatalogQuery, as_star_frame, query_hash, select_answer

__all__ = ["ANSWER_COLUMNS", "AnswerCache", "CachedProvider", "NoCachedAnswer", "answer_table"]

#: Columns of the ``catalog_answer`` artifact.
ANSWER_COLUMNS: tuple[str, ...] = tuple(CATALOG_ANSWER.schema.names)


class NoCachedAnswer(LookupError):
    """Offline, a query has no cached answer."""

    def __init__(self, region: str, key: str, provider_id: str, command: str | None = None):
        self.region, self.key, self.provider_id = region, key, provider_id
        command = command or "skyrange catalog fetch NIGHT (same catalog parameters)"
        super().__init__(
            f"region {region}: no cached answer of {provider_id} for query {key}; fetch it "
            f"once online with `{command}`")


def answer_table(key: str, provider_id: str, query: CatalogQuery, stars: pd.DataFrame,
                 retrieved_utc: _dt.datetime | pd.Timestamp) -> pd.DataFrame:
    """The rows of the ``catalog_answer`` artifact recording one answer.

    One row per star; an answer without stars is one row whose star columns are null, so
    that "asked, and the catalog has nothing there" is cached too.
    """
    stars = as_star_frame(stars)
    n = len(stars)
    when = pd.Timestamp(retrieved_utc)
    when = when.tz_localize("UTC") if when.tzinfo is None else when.tz_convert("UTC")
    meta = {"query_hash": key, "provider": provider_id, "query": query.to_json(),
            "retrieved_utc": when, "n_stars": n}
    if n == 0:
        row = {**meta, **{c: None for c in COLUMNS}}
        return pd.DataFrame([row], columns=list(ANSWER_COLUMNS))
    out = stars.copy()
    for name, value in meta.items():
        out[name] = value
    return out[list(ANSWER_COLUMNS)]


class AnswerCache:
    """Cached answers, one table per region holding every query's rows (``catalog_answer``).

    Parameters
    ----------
    load : callable(region) -> pandas.DataFrame or pyarrow.Table or None
        The region's cached table, None when there is none.
    save : callable(region, pandas.DataFrame), optional
        Writes the region's whole table; without it the cache is read-only.
    """

    def __init__(self, load: Callable[[str], object],
                 save: Callable[[str, pd.DataFrame], object] | None = None):
        self._load = load
        self._save = save

    @property
    def writable(self) -> bool:
        return self._save is not None

    def table(self, region: str) -> pd.DataFrame:
        data = self._load(region)
        if data is None:
            return pd.DataFrame(columns=list(ANSWER_COLUMNS))
        return data.to_pandas() if hasattr(data, "to_pandas") else pd.DataFrame(data)

    def get(self, region: str, key: str) -> pd.DataFrame | None:
        """The cached stars of query ``key`` (catalog epoch), or None if never cached."""
        table = self.table(region)
        rows = table.loc[table["query_hash"] == key]
        if not len(rows):
            return None
        rows = rows.loc[rows["star_id"].notna()]
        return as_star_frame(rows.reset_index(drop=True))

    def put(self, region: str, key: str, provider_id: str, query: CatalogQuery,
            stars: pd.DataFrame, retrieved_utc=None) -> None:
        """Store an answer, replacing any earlier answer of the same key."""
        if self._save is None:
            raise PermissionError("this answer cache is read-only")
        when = retrieved_utc if retrieved_utc is not None else pd.Timestamp.now(tz="UTC")
        table = self.table(region)
        table = table.loc[table["query_hash"] != key]
        new = answer_table(key, provider_id, query, stars, when)
        merged = new if not len(table) else pd.concat([table, new], ignore_index=True)
        self._save(region, merged)


class CachedProvider(CatalogProvider):
    """An online provider whose answers go through an :class:`AnswerCache` for one region.

    A cached answer is always used. Otherwise: ``offline`` raises :class:`NoCachedAnswer`
    (its message names ``fetch_command``, the way to fill the cache); online, the inner
    provider is asked and its answer stored (``refresh`` asks again even when an answer is
    cached).
    """

    def __init__(self, provider: OnlineProvider, cache: AnswerCache, region: str, *,
                 offline: bool = True, refresh: bool = False, fetch_command: str | None = None):
        self.provider = provider
        self.fetch_command = fetch_command
        self.cache = cache
        self.region = region
        self.offline = offline
        self.refresh = refresh
        self.id = provider.id
        self.last_key: str | None = None
        self.last_from_cache: bool | None = None

    def raw(self, query: CatalogQuery) -> pd.DataFrame:
        """The cached (or freshly fetched and cached) answer at the catalog's epoch."""
        key = query_hash(self.provider.id, query)
        self.last_key = key
        cached = None if self.refresh and not self.offline else self.cache.get(self.region, key)
        if cached is not None:
            self.last_from_cache = True
            return cached
        if self.offline:
            raise NoCachedAnswer(self.region, key, self.provider.id, self.fetch_command)
        raw = self.provider.fetch(query)
        self.cache.put(self.region, key, self.provider.id, query, raw)
        self.last_from_cache = False
        return as_star_frame(raw)

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        return select_answer(self.raw(query), query)
