"""``skyrange simulate``: write a simulated stereo night into the archive."""

from __future__ import annotations

import argparse
import json
import shutil

from schemas import Archive, ContractError, read_manifest

__all__ = ["register", "replace_night"]


def replace_night(archive: Archive, night: str, overwrite: bool) -> None:
    """Make room for a simulated night: refuse to touch an existing one unless ``overwrite``,
    and never overwrite a night that was not simulated (real data is never deleted here)."""
    folder = archive.night_dir(night)
    if not folder.exists() or not any(folder.iterdir()):
        return
    if not overwrite:
        raise ContractError(f"night {night} already exists in {archive.root}; use --overwrite "
                            "to replace it")
    manifest = folder / "night.toml"
    if not manifest.exists() or not read_manifest(manifest).description.startswith("simulated"):
        raise ContractError(f"night {night} in {archive.root} is not a simulated night; "
                            "refusing to overwrite it")
    shutil.rmtree(folder)


def _run(args: argparse.Namespace) -> int:
    from pipelines.simulate import get_scenario, simulate_night

    archive = Archive(args.archive)
    scenario = get_scenario(args.scenario)
    changes = {}
    if args.jpeg_quality is not None:
        changes["jpeg_quality"] = args.jpeg_quality
    if args.cloud_fraction is not None:
        changes["cloud_fraction"] = args.cloud_fraction
    if args.max_pairs is not None:
        changes["max_pairs"] = args.max_pairs
    if changes:
        scenario = scenario.with_(**changes)
    night = args.night or scenario.night
    replace_night(archive, night, args.overwrite)
    result = simulate_night(archive, scenario, seed=args.seed, tle_path=args.tle, night=night,
                            workers=args.workers)
    summary = {"night": result.night, "path": str(result.root), "frames": result.frames,
               "pairs": result.pairs, "objects": result.objects,
               "seconds": round(result.seconds, 1)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"simulated night {result.night} (scenario {scenario.name}, seed {args.seed}): "
              f"{result.frames} frames, {result.pairs} pairs, {result.objects} objects in "
              f"{result.seconds:.1f} s -> {result.root}")
    return 0


def register(subparsers) -> None:
    from pipelines.simulate import SCENARIOS

    p = subparsers.add_parser(
        "simulate", help="write a simulated stereo night (raw frames, manifest, TLEs, star "
                         "catalog, ground truth) into the archive",
        description="Scenarios: " + "; ".join(f"{k}: {v.description}"
                                              for k, v in sorted(SCENARIOS.items())))
    p.add_argument("night", nargs="?", help="night id (default: the scenario's date)")
    p.add_argument("--scenario", default="small", choices=sorted(SCENARIOS))
    p.add_argument("--seed", type=int, default=0, help="same seed, same bytes (default 0)")
    p.add_argument("--tle", metavar="FILE",
                   help="real element sets: the passes' objects are taken from this file by "
                        "name (e.g. ../shared/testdata/tle_2012-10-22_gnss_molniya.txt); "
                        "without it synthetic element sets cross the same fields")
    p.add_argument("--workers", type=int, default=None,
                   help="render processes (default: the machine's cores)")
    p.add_argument("--jpeg-quality", type=int, help="JPEG round trip of every frame")
    p.add_argument("--cloud-fraction", type=float, help="fraction of frames behind clouds")
    p.add_argument("--max-pairs", type=int, help="stop after this many pairs")
    p.add_argument("--overwrite", action="store_true", help="replace an existing simulated night")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=_run)
