"""``skyrange demo``: the main job on built-in data.

Simulates a small stereo night (scenario ``small``: two stations 36.5 km apart, one GPS-like
pass, 10 pairs) into the archive, runs the whole night pipeline on it, and prints the
Table-2-style summary next to the simulator's ground truth, and the path of the HTML report.
"""

from __future__ import annotations

import argparse

import numpy as np

from schemas import Archive, read_table

__all__ = ["register"]

DEMO_NIGHT = "demo-small"


def _run(args: argparse.Namespace) -> int:
    from pipelines.executors import make_executor
    from pipelines.night import Progress, run_nights
    from pipelines.simulate import get_scenario, simulate_night

    from .report import format_summary, report_summary

    archive = Archive(args.archive)
    night = args.night
    if night not in archive.nights() or args.fresh:
        from .simulate import replace_night

        replace_night(archive, night, overwrite=True)
        result = simulate_night(archive, get_scenario(args.scenario), seed=args.seed,
                                night=night, workers=args.workers)
        print(f"simulated {result.frames} frames ({result.pairs} stereo pairs) of night "
              f"{night} in {result.seconds:.1f} s -> {result.root}")
    else:
        print(f"night {night} is already in {archive.root} (use --fresh to simulate it again)")
    with make_executor(args.workers, start_now=True) as executor:
        (report,) = run_nights(archive, [night], executor=executor, progress=Progress())
    for r in report.results:
        print(f"  stage {r.stage:12s} {r.status:8s} {r.seconds:6.2f} s")
    if report.error:
        print(f"the night failed: {report.error}")
        return 1
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    both = truth[truth.visible_left & truth.visible_right]
    print("ground truth (simulator):")
    for (obj, name, cls_), grp in both.groupby(["object_id", "name", "orbit_class"]):
        print(f"  {name + ' (' + obj + ')':28s} {cls_:12s} in both fields in {len(grp)} pairs, "
              f"mean range {np.mean(grp.range_left_km):.2f} km")
    print("measured (skyrange, Table 2 of the paper):")
    print(format_summary(report_summary(archive, night)))
    print(f"HTML report: {archive.path('report_html', night=night).resolve()}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="simulate a small stereo night and process it")
    p.add_argument("--night", default=DEMO_NIGHT, help=f"night id (default {DEMO_NIGHT})")
    p.add_argument("--scenario", default="small", help="simulator scenario (default small)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--fresh", action="store_true", help="simulate the night again")
    p.set_defaults(func=_run)
