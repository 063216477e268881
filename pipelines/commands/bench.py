"""``skyrange bench``: the night benchmark (:mod:`pipelines.bench`), its figures beside their
targets and the last recorded ones (:mod:`pipelines.bench_report`)."""

from __future__ import annotations

import argparse
import json
import sys

from pipelines.bench import REFERENCE, run_bench
from pipelines.bench_report import comparable, format_bench, read_reference, record_reference

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmark the night pipeline on a simulated "
                                            "full-size night (1 and N workers)")
    p.add_argument("--pairs", type=int, default=300,
                   help="stereo pairs at most (default 300: the whole paper night, 231 pairs; "
                        "for a real night's length: --scenario night3h --pairs 1350)")
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--scenario", default="paper",
                   help="paper (the paper's night, 231 pairs) or night3h (3 hours at 8 s, "
                        "1,350 pairs); simulated once and kept in the cache")
    p.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    p.add_argument("--repeat", type=int, default=3,
                   help="runs per worker count; the median one is reported (default 3)")
    p.add_argument("--no-side-by-side", dest="side_by_side", action="store_false",
                   help="skip the hardware's own figure (as many 1-worker runs at once as the "
                        "most workers)")
    p.add_argument("--record", action="store_true",
                   help=f"write the figures as the new reference ({REFERENCE}); commit it "
                        "with the change that moved them")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    workers = tuple(sorted({int(w) for w in args.workers.split(",") if w.strip()}))
    if not workers or min(workers) < 1:
        print("--workers: give worker counts >= 1, e.g. 1,2", file=sys.stderr)
        return 2
    quiet = (lambda *a, **k: print(*a, **k, file=sys.stderr)) if args.json else print
    b = run_bench(args.pairs, args.seed, args.scenario, workers, repeat=args.repeat,
                  side_by_side=args.side_by_side, log=quiet)
    ref = read_reference()
    if comparable(b, ref):
        b["reference"] = ref
    print(json.dumps(b, indent=1, sort_keys=True) if args.json else format_bench(b, ref))
    if args.record:
        quiet(f"figures recorded in {record_reference(b)}")
    return 0
