"""CLI commands of the catalog stage: catalog import, query and fetch.

    skyrange catalog import tycho2 CATALOG.DAT OUT.parquet
    skyrange catalog import csv STARS.csv OUT.parquet [--ra-col ...]
    skyrange catalog query CATALOG.parquet --ra --dec --width --height [--mag-min --mag-max]
    skyrange catalog fetch NIGHT [--vizier-catalog NAME] [--refresh]   (online, astroquery)

Each command's ``func`` takes the parsed ``args`` and returns the exit status: 0 on success,
2 on bad input (the message, naming the file, goes to stderr).
"""

from __future__ import annotations

import argparse
import json
import sys

from algorithms.catalog import (
    VIZIER_CATALOGS,
    CatalogConfig,
    LocalCatalog,
    fetch_answers,
    import_csv,
    import_tycho2,
)
from schemas import Archive

from .common import command_group, reports_errors

__all__ = ["register", "cmd_import_tycho2", "cmd_import_csv", "cmd_query", "cmd_fetch"]


# --------------------------------------------------------------------------------------------
# catalog import / query
# --------------------------------------------------------------------------------------------

@reports_errors
def cmd_import_tycho2(args: argparse.Namespace) -> int:
    """Tycho-2 catalog.dat -> local catalog."""
    n = import_tycho2(args.src, args.out, band_deg=args.band_deg)
    print(f"{args.out}: {n} stars from {args.src}")
    return 0


@reports_errors
def cmd_import_csv(args: argparse.Namespace) -> int:
    """CSV star list -> local catalog."""
    n = import_csv(args.src, args.out, ra_col=args.ra_col, dec_col=args.dec_col,
                   mag_col=args.mag_col, id_col=args.id_col, epoch_jyear=args.epoch,
                   catalog=args.catalog_name, pm_ra_col=args.pm_ra_col,
                   pm_dec_col=args.pm_dec_col, band_deg=args.band_deg)
    print(f"{args.out}: {n} stars from {args.src}")
    return 0


def _printable(df):
    """float32 columns as the float64 of their shortest repr (9.989798, not 9.989797592...)."""
    out = df.copy()
    for col in out.columns:
        if out[col].dtype == "float32":
            out[col] = out[col].to_numpy().astype(str).astype("float64")
    return out


@reports_errors
def cmd_query(args: argparse.Namespace) -> int:
    """Stars of a box from a local catalog: CSV (or one JSON object) on stdout."""
    with LocalCatalog(args.catalog) as cat:
        df = cat.query_box(args.ra, args.dec, args.width, args.height, mag_min=args.mag_min,
                           mag_max=args.mag_max, epoch_jyear=args.epoch)
    read, total = len(df.attrs["row_groups"]), df.attrs["row_groups_total"]
    if args.json:
        stars = json.loads(_printable(df).to_json(orient="records", double_precision=15))
        print(json.dumps({"catalog": str(args.catalog), "count": len(df),
                          "row_groups_read": read, "row_groups_total": total,
                          "stars": stars}))
        return 0
    _printable(df).to_csv(sys.stdout, index=False)
    print(f"{len(df)} stars (read {read} of {total} row groups)", file=sys.stderr)
    return 0


@reports_errors
def cmd_fetch(args: argparse.Namespace) -> int:
    """Fill the archive's cache of online catalog answers for a night (network needed)."""
    try:
        config = CatalogConfig(provider="vizier", vizier_catalog=args.vizier_catalog,
                               mag_min=args.mag_min, mag_max=args.mag_max,
                               margin_px=args.margin_px,
                               min_separation_arcsec=args.min_separation_arcsec)
        table = fetch_answers(Archive(getattr(args, "archive", None)), args.night, config,
                              refresh=args.refresh)
    except (ImportError, ConnectionError) as exc:
        print(f"skyrange: error: {exc}", file=sys.stderr)
        return 2
    for row in table.itertuples(index=False):
        how = "already cached" if row.cached else "fetched"
        print(f"{args.night} {row.region}: {row.n_stars} stars, query {row.query_hash} ({how})")
    print(f"now run: skyrange run {args.night} --stage catalog --set provider=vizier "
          f"--set vizier_catalog={args.vizier_catalog}" + "".join(
              f" --set {k}={getattr(args, k)!r}" for k, d in _FETCH_DEFAULTS.items()
              if getattr(args, k) != d))
    return 0


_FETCH_DEFAULTS = {"mag_min": CatalogConfig().mag_min, "mag_max": CatalogConfig().mag_max,
                   "margin_px": CatalogConfig().margin_px,
                   "min_separation_arcsec": CatalogConfig().min_separation_arcsec}


# --------------------------------------------------------------------------------------------
# registration
# --------------------------------------------------------------------------------------------

def register(subparsers) -> None:
    """Add ``catalog {import,query,fetch}`` to a CLI's subparsers."""
    catalog = command_group(subparsers, "catalog", "local star catalog: import, query (Sec. 4.2)")
    imp = catalog.add_parser("import", help="build a local catalog file (Parquet)")
    fmt = imp.add_subparsers(dest="import_format", metavar="FORMAT", required=True)

    p = fmt.add_parser("tycho2", help="from Tycho-2 catalog.dat (or tyc2.dat, .gz accepted)")
    p.add_argument("src", metavar="SRC", help="Tycho-2 main catalogue file")
    p.add_argument("out", metavar="OUT", help="Parquet file to write")
    p.add_argument("--band-deg", type=float, default=1.0, help="declination band (deg)")
    p.set_defaults(func=cmd_import_tycho2)

    p = fmt.add_parser("csv", help="from a CSV of RA, Dec (deg, ICRS) and magnitude")
    p.add_argument("src", metavar="SRC", help="CSV file with a header line")
    p.add_argument("out", metavar="OUT", help="Parquet file to write")
    p.add_argument("--ra-col", default="ra_deg", help="RA column, deg (default: ra_deg)")
    p.add_argument("--dec-col", default="dec_deg", help="Dec column, deg (default: dec_deg)")
    p.add_argument("--mag-col", default="mag", help="magnitude column (default: mag)")
    p.add_argument("--id-col", help="integer star id column (default: the row number)")
    p.add_argument("--pm-ra-col", help="proper motion in RA*cos(Dec) column, mas/yr")
    p.add_argument("--pm-dec-col", help="proper motion in Dec column, mas/yr")
    p.add_argument("--epoch", type=float, default=2000.0,
                   help="epoch of the positions, Julian year (default: 2000.0)")
    p.add_argument("--catalog-name", default="csv",
                   help="value of the 'catalog' column (default: csv)")
    p.add_argument("--band-deg", type=float, default=1.0, help="declination band (deg)")
    p.set_defaults(func=cmd_import_csv)

    p = catalog.add_parser(
        "query", help="stars in a box of a local catalog",
        description="Stars with |dec - DEC| <= HEIGHT/2 and |ra - RA| cos(dec) <= WIDTH/2, "
                    "sorted by star_id; CSV on stdout (summary on stderr) or one JSON object.")
    p.add_argument("catalog", metavar="CATALOG", help="local catalog Parquet file")
    p.add_argument("--ra", type=float, required=True, help="box centre RA (deg)")
    p.add_argument("--dec", type=float, required=True, help="box centre Dec (deg)")
    p.add_argument("--width", type=float, required=True, help="box width on the sky (deg)")
    p.add_argument("--height", type=float, required=True, help="box height (deg)")
    p.add_argument("--mag-min", type=float, help="brightest magnitude kept (paper: 9)")
    p.add_argument("--mag-max", type=float, help="faintest magnitude kept (paper: 12)")
    p.add_argument("--epoch", type=float,
                   help="move stars by proper motion to this Julian year (e.g. 2012.809)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object: catalog, count, row_groups_read, row_groups_total, "
                        "stars (list of rows)")
    p.set_defaults(func=cmd_query)

    p = catalog.add_parser(
        "fetch", help="ask VizieR (online, needs astroquery) the catalog stage's queries of a "
                      "night and cache the answers in the archive",
        description="For each sky region of NIGHT, the query the catalog stage makes with "
                    "provider=vizier is sent to VizieR once and its answer stored as "
                    "NIGHT/catalog_cache/REGION.parquet; the stage then reads it offline. "
                    "Give the same catalog parameters the stage will run with. Needs "
                    "`pip install astroquery` and network access.")
    p.add_argument("night", metavar="NIGHT")
    p.add_argument("--vizier-catalog", default=CatalogConfig().vizier_catalog,
                   choices=sorted(VIZIER_CATALOGS), help="VizieR table (default: tycho2)")
    for key, default in _FETCH_DEFAULTS.items():
        p.add_argument(f"--{key.replace('_', '-')}", dest=key, type=float, default=default,
                       help=f"the stage's {key} (default: {default:g})")
    p.add_argument("--refresh", action="store_true",
                   help="ask again even where an answer is cached (replaces it)")
    p.set_defaults(func=cmd_fetch)
