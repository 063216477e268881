"""``skyrange ingest``: make a night from a folder of raw-contract frames."""

from __future__ import annotations

import argparse
import json

from schemas import Archive

__all__ = ["register"]


def _run(args: argparse.Namespace) -> int:
    from pipelines.ingest import ingest_folder

    result = ingest_folder(Archive(args.archive), args.folder, args.night, tle=args.tle,
                           catalog=args.catalog, left=args.left)
    rejected = result.log[result.log.status != "ingested"]
    if args.json:
        print(json.dumps({"night": result.night, "ingested": result.ingested,
                          "rejected": result.rejected, "stations": result.stations,
                          "regions": result.regions,
                          "problems": rejected[["source_path", "status", "reason"]]
                          .to_dict(orient="records")}))
        return 0
    print(f"night {result.night}: {result.ingested} frames ingested from {args.folder} "
          f"(stations {', '.join(result.stations)}; regions {', '.join(result.regions)})")
    for row in rejected.itertuples():
        print(f"  {row.status}: {row.source_path}: {row.reason}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ingest", help="make a night from a folder (searched recursively) of frames that "
                       "follow the raw frame contract",
        description="Frames are validated and copied in with their hashes checked; the night "
                    "manifest is derived from their headers; a frame that breaks the contract "
                    "is listed with its reason and the ingest goes on.")
    p.add_argument("folder", metavar="FOLDER")
    p.add_argument("--night", required=True, help="id of the new night (e.g. 2012-10-22)")
    p.add_argument("--tle", metavar="FILE", help="element sets for predictions")
    p.add_argument("--catalog", metavar="FILE",
                   help="star catalog: Parquet, or CSV with ra_deg, dec_deg, mag")
    p.add_argument("--left", metavar="STATION",
                   help="the left station of the pairs (default: the first by name)")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(func=_run)
