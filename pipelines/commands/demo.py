"""``skyrange demo``: the main job on built-in data.

Simulates a small stereo night (scenario ``small``) into the archive, runs every registered
stage on it, and prints what the night holds, with the ground truth beside it.
"""

from __future__ import annotations

import argparse

import numpy as np

from schemas import Archive, read_table

__all__ = ["register"]

DEMO_NIGHT = "demo-small"


def _run(args: argparse.Namespace) -> int:
    from pipelines.runner import run_stage, stage_order
    from pipelines.simulate import get_scenario, simulate_night

    archive = Archive(args.archive)
    night = args.night
    if night not in archive.nights() or args.fresh:
        from .simulate import replace_night

        replace_night(archive, night, overwrite=True)
        result = simulate_night(archive, get_scenario("small"), seed=args.seed, night=night,
                                workers=args.workers)
        print(f"simulated {result.frames} frames ({result.pairs} stereo pairs) of night "
              f"{night} in {result.seconds:.1f} s -> {result.root}")
    else:
        print(f"night {night} is already in {archive.root} (use --fresh to simulate it again)")
    stages = stage_order()
    for cls in stages:
        res = run_stage(cls(), archive, night)
        print(f"  stage {res.stage}: {res.status} ({len(res.outputs)} outputs, "
              f"{res.seconds:.2f} s)")
    manifest = archive.manifest(night)
    frames = {s.id: len(archive.find("raw_frame", night=night, station=s.id))
              for s in manifest.stations}
    print("stations: " + ", ".join(f"{k} ({v} frames)" for k, v in frames.items()))
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    both = truth[truth.visible_left & truth.visible_right]
    print("ground truth (what the stereo pipeline must find):")
    print(f"  {'object':24s} {'class':12s} {'pairs':>5s} {'mean range km':>14s}")
    for (obj, name, cls_), grp in both.groupby(["object_id", "name", "orbit_class"]):
        print(f"  {name + ' (' + obj + ')':24s} {cls_:12s} {len(grp):5d} "
              f"{np.mean(grp.range_left_km):14.2f}")
    if not stages:
        print("no processing stages are registered yet: the night is ready for them")
    print(f"night folder: {archive.night_dir(night)}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="simulate a small stereo night and process it")
    p.add_argument("--night", default=DEMO_NIGHT, help=f"night id (default {DEMO_NIGHT})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--fresh", action="store_true", help="simulate the night again")
    p.set_defaults(func=_run)
