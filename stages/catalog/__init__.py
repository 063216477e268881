"""Catalog stage: intrinsic calibration from star pairs (Sec. 3.2) and the local star catalog
with region queries (Sec. 4.2).

Modules: :mod:`.focal` (eq. 1-3, star tables, Fig. 3), :mod:`.local` (catalog file, queries,
crowded stars), :mod:`.importers` (Tycho-2, CSV), :mod:`.errors`.
"""

from .errors import CatalogError
from .focal import (
    FocalEstimate,
    StarSet,
    estimate_focal,
    pair_focal_lengths,
    plot_focal_pairs,
    read_star_table,
)
from .importers import import_csv, import_tycho2, tycho2_designation, tycho2_star_id
from .local import (
    COLUMNS,
    SCHEMA,
    LocalCatalog,
    QueryPlan,
    apply_proper_motion,
    drop_crowded,
    write_catalog,
)

__all__ = [
    "COLUMNS",
    "SCHEMA",
    "CatalogError",
    "FocalEstimate",
    "LocalCatalog",
    "QueryPlan",
    "StarSet",
    "apply_proper_motion",
    "drop_crowded",
    "estimate_focal",
    "import_csv",
    "import_tycho2",
    "pair_focal_lengths",
    "plot_focal_pairs",
    "read_star_table",
    "tycho2_designation",
    "tycho2_star_id",
    "write_catalog",
]
