"""The night benchmark (``skyrange bench``, ``make bench``): issue 6's figures, measured.

A simulated night like the paper's (full-size 2352 x 1568 frames, real element sets) of at
most ``pairs`` stereo pairs (the whole paper night has 231) is processed from scratch with
1 worker (this process's code, no dask) and with a LocalCluster of N workers, each run in a
fresh process so that nothing one run cached (headers, hashes) helps the next, and so that
memory is measured per run.

Figures, each beside its target and beside the paper's 10 s per pair:

- per stage, the median time per item of work (a frame for star matching, a pair otherwise),
  from the 1-worker run's per-unit timings (whole-night stages: their time / pairs);
- end to end, seconds per pair per core (1 worker);
- throughput in pairs per second with 1 and N workers, and the scaling efficiency;
- peak resident memory of the driver and of every worker.

The cluster's start (worker processes importing astropy, OpenCV and the stages) is timed
apart and not counted in the throughput: it is paid once per ``skyrange run``, whatever the
number of nights. The simulated night is kept in the cache (``$SKYRANGE_CACHE``/bench), keyed
by the simulator's source, so a second benchmark starts at once.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["TARGETS", "run_bench", "format_bench", "cached_night"]

PAPER_S_PER_PAIR = 10.0
NIGHT_PAIRS = 1350  # a 3-hour night at the paper's cadence

#: the issues' targets (s per item on one core unless said): warm star matching per frame
#: (issue 4), differencing per pair (issue 5). Issue 8's 5 ms is for correspondence and
#: triangulation alone, without reading the pair's tables: its own bench prints it.
TARGETS: dict[str, Any] = {
    "stages": {"calibrate": 0.05, "difference": 0.06},
    "end_to_end_s_per_pair": 0.25,
    "scaling_efficiency": 0.80,
    "night_minutes": 3.0,
    "peak_rss_mib": 1536.0,
}


def _source_digest() -> str:
    """What the simulated night depends on: the simulator's, the frame writer's and the
    scenario data's source."""
    here = Path(__file__).resolve().parent.parent
    files = sorted((here / "pipelines" / "simulate").rglob("*.py")) + [
        here / "schemas" / "frames.py", here / "geometry" / "orbits.py"]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(here).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cached_night(pairs: int, seed: int, scenario: str = "paper", cache: Path | None = None,
                 workers: int | None = None, log=print) -> tuple[Path, str]:
    """(archive root, night) of a simulated benchmark night, simulating it once per source."""
    from geometry._iers import cache_dir
    from pipelines.simulate import get_scenario, simulate_night
    from schemas import Archive

    base = Path(cache) if cache is not None else cache_dir() / "bench"
    root = base / f"{scenario}-{pairs}p-seed{seed}-{_source_digest()}"
    if root.is_dir() and any(Archive(root).nights()):
        return root, Archive(root).nights()[0]
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".sim-", dir=base))
    t0 = time.perf_counter()
    log(f"simulating a {scenario} night of {pairs} pairs (seed {seed}) into the cache ...")
    sc = get_scenario(scenario).with_(max_pairs=pairs)
    result = simulate_night(Archive(tmp), sc, seed=seed, workers=workers)
    log(f"  {result.frames} frames, {result.pairs} pairs in {time.perf_counter() - t0:.0f} s")
    try:
        tmp.rename(root)
    except OSError:  # another benchmark made it meanwhile
        shutil.rmtree(tmp, ignore_errors=True)
    return root, Archive(root).nights()[0]


# -- one measured run, in its own process ------------------------------------------------------


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _child(root: str, night: str, workers: int) -> dict:
    import cv2

    from pipelines.executors import make_executor
    from pipelines.night import run_nights
    from schemas import Archive

    cv2.setNumThreads(1)  # as in every worker (pipelines.worker_preload): one core each
    executor = make_executor(workers, start_now=True)
    t0 = time.perf_counter()
    if workers > 1:
        executor.wait_ready()
    start_s = time.perf_counter() - t0
    try:
        t1 = time.perf_counter()
        (report,) = run_nights(Archive(root), [night], executor=executor)
        seconds = time.perf_counter() - t1
        worker_rss = (sorted(executor.client.run(_peak_rss_mib).values())
                      if workers > 1 else [])
    finally:
        executor.close()
    return {"workers": workers, "seconds": seconds, "cluster_start_s": start_s,
            "error": report.error,
            "stages": {r.stage: {"seconds": r.seconds, "status": r.status,
                                 "unit_times": [[u, s, n] for u, s, n in r.unit_times]}
                       for r in report.results},
            "detections": (report.summary or {}).get("tables", {}).get("detections"),
            "pairs": (report.summary or {}).get("status", {}).get("pairs", {}).get("paired",
                                                                                   0),
            "driver_rss_mib": _peak_rss_mib(), "worker_rss_mib": worker_rss}


def _measure(source: Path, night: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="skyrange-bench-") as tmp:
        dest = Path(tmp) / "archive"
        shutil.copytree(source / night, dest / night)
        # one thread per process (OpenCV, BLAS): "per core" means one core, and each worker
        # of the cluster is given one
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}
        out = subprocess.run([sys.executable, "-m", "pipelines.bench", "--child", str(dest),
                              night, str(workers)], capture_output=True, text=True, env=env)
        if out.returncode != 0:
            raise RuntimeError(f"benchmark run with {workers} workers failed:\n{out.stderr}")
        run = json.loads(out.stdout.strip().splitlines()[-1])
    if run["error"]:
        raise RuntimeError(f"benchmark run with {workers} workers: {run['error']}")
    return run


def _stage_medians(run: dict, pairs: int) -> dict:
    from stages.base import STAGES

    out = {}
    for name, st in run["stages"].items():
        times = st["unit_times"]
        cls = STAGES.get(name)
        if times:
            per = [s / max(n, 1) for _, s, n in times]
            out[name] = {"median_s": statistics.median(per), "per": cls.unit_kind if cls
                         else "pair", "units": len(times), "total_s": st["seconds"]}
        else:  # a whole-night stage: its share per pair
            out[name] = {"median_s": st["seconds"] / pairs, "per": "pair (whole night)",
                         "units": 0, "total_s": st["seconds"]}
    return out


def run_bench(pairs: int = 300, seed: int = 11, scenario: str = "paper",
              workers: tuple[int, ...] = (1, 2), cache: Path | None = None,
              repeat: int = 1, log=print) -> dict:
    """Measure; the dict is what ``skyrange bench --json`` prints.

    With ``repeat`` > 1 each worker count runs that many times, alternating, and the run of
    median duration stands for it (a shared or virtual machine's timings vary by 20-30 %
    from run to run); every duration is kept under ``all_seconds``.
    """
    root, night = cached_night(pairs, seed, scenario, cache, log=log)
    trials: dict[str, list[dict]] = {str(n): [] for n in workers}
    for k in range(max(int(repeat), 1)):
        for n in workers:
            log(f"running the night with {n} worker{'s' if n > 1 else ''}"
                + (f" ({k + 1} of {repeat})" if repeat > 1 else "") + " ...")
            trials[str(n)].append(_measure(root, night, n))
    runs = {k: sorted(v, key=lambda r: r["seconds"])[(len(v) - 1) // 2]
            for k, v in trials.items()}
    n_pairs = runs[str(min(workers))]["pairs"]
    if not n_pairs:
        raise RuntimeError(f"benchmark night {night} in {root}: no stereo pairs were paired")
    base = runs[str(min(workers))]
    rate = {k: n_pairs / r["seconds"] for k, r in runs.items()}
    most = str(max(workers))
    eff = (rate[most] / (int(most) / int(min(workers)) * rate[str(min(workers))])
           if len(runs) > 1 else None)
    # The fastest runs too, as timeit reports them: on a shared or virtual machine a slower run
    # is the machine's doing (other tenants), not the code's, and the medians of few runs of
    # each worker count can fall on a slow 1-worker and a fast 2-worker run or the reverse.
    best = {k: n_pairs / min(r["seconds"] for r in v) for k, v in trials.items()}
    eff_best = (best[most] / (int(most) / int(min(workers)) * best[str(min(workers))])
                if len(runs) > 1 else None)
    rss = [r["driver_rss_mib"] for r in runs.values()] + [
        w for r in runs.values() for w in r["worker_rss_mib"]]
    return {
        "scenario": scenario, "seed": seed, "pairs": n_pairs, "frame_shape": [1568, 2352],
        "stages": _stage_medians(base, n_pairs),
        "end_to_end_s_per_pair": base["seconds"] / n_pairs * int(min(workers)),
        "pairs_per_s": rate,
        "seconds": {k: r["seconds"] for k, r in runs.items()},
        "all_seconds": {k: [r["seconds"] for r in v] for k, v in trials.items()},
        "stage_seconds": {k: {name: st["seconds"] for name, st in r["stages"].items()}
                          for k, r in runs.items()},
        "scaling_efficiency": eff,
        "pairs_per_s_best": best,
        "scaling_efficiency_best": eff_best,
        "cluster_start_s": {k: r["cluster_start_s"] for k, r in runs.items()},
        "night_minutes": {k: (NIGHT_PAIRS / v + runs[k]["cluster_start_s"]) / 60
                          for k, v in rate.items()},
        "peak_rss_mib": max(rss),
        "worker_rss_mib": {k: r["worker_rss_mib"] for k, r in runs.items()},
        "detections": {k: r["detections"] for k, r in runs.items()},
        "targets": TARGETS, "paper_s_per_pair": PAPER_S_PER_PAIR,
    }


def format_bench(b: dict) -> str:
    """The figures as a table, each beside its target and the paper's 10 s per pair."""
    t = TARGETS
    lines = [f"night benchmark: {b['pairs']} pairs of 2352 x 1568 frames ({b['scenario']} "
             f"scenario, seed {b['seed']})",
             f"  {'stage':12s} {'median':>10s}  per                  target"]
    for name, st in b["stages"].items():
        target = t["stages"].get(name)
        lines.append(f"  {name:12s} {st['median_s'] * 1e3:8.1f} ms  {st['per']:20s} "
                     + (f"{target * 1e3:.0f} ms" if target else "-"))
    e2e = b["end_to_end_s_per_pair"]
    lines.append(f"  end to end: {e2e:.3f} s per pair per core (target "
                 f"{t['end_to_end_s_per_pair']} s; paper {PAPER_S_PER_PAIR:.0f} s: "
                 f"{PAPER_S_PER_PAIR / e2e:.0f}x faster)")
    for k, v in b["pairs_per_s"].items():
        lines.append(f"  {k} worker{'s' if k != '1' else ' '}: {v:6.2f} pairs/s "
                     f"({b['seconds'][k]:.1f} s; cluster start {b['cluster_start_s'][k]:.1f} s "
                     f"apart); a {NIGHT_PAIRS}-pair night: {b['night_minutes'][k]:.1f} min"
                     + (f" (target {t['night_minutes']:.0f} min on 2 cores)" if k == "2"
                        else ""))
    runs = b.get("all_seconds", {})
    if any(len(v) > 1 for v in runs.values()):
        lines.append("  runs (the median one is shown): " + "; ".join(
            f"{k} worker{'s' if k != '1' else ''} " + ", ".join(f"{s:.1f}" for s in v) + " s"
            for k, v in runs.items()))
    if b["scaling_efficiency"] is not None:
        best = b.get("scaling_efficiency_best")
        lines.append(f"  scaling efficiency: {b['scaling_efficiency']:.0%} of the median runs"
                     + (f", {best:.0%} of the fastest" if best is not None and
                        any(len(v) > 1 for v in runs.values()) else "")
                     + f" (target {t['scaling_efficiency']:.0%})")
    lines.append(f"  peak memory: {b['peak_rss_mib']:.0f} MiB in any process (target < "
                 f"{t['peak_rss_mib']:.0f} MiB per worker)")
    return "\n".join(lines)


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmark the night pipeline on a simulated "
                                            "full-size night (1 and N workers)")
    p.add_argument("--pairs", type=int, default=300,
                   help="stereo pairs at most (default 300: the whole paper night, 231 pairs; "
                        "a night's fixed costs, report and catalog, weigh as on a real night "
                        "of ~1,350 pairs only on a long one)")
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    p.add_argument("--repeat", type=int, default=3,
                   help="runs per worker count; the median one is reported (default 3)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    workers = tuple(sorted({int(w) for w in args.workers.split(",") if w.strip()}))
    if not workers or min(workers) < 1:
        print("--workers: give worker counts >= 1, e.g. 1,2", file=sys.stderr)
        return 2
    quiet = (lambda *a, **k: print(*a, **k, file=sys.stderr)) if args.json else print
    b = run_bench(args.pairs, args.seed, args.scenario, workers, repeat=args.repeat,
                  log=quiet)
    print(json.dumps(b, indent=1, sort_keys=True) if args.json else format_bench(b))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        os.environ.setdefault("PYTHONHASHSEED", "0")
        print(json.dumps(_child(sys.argv[2], sys.argv[3], int(sys.argv[4]))))
    else:
        sys.exit("usage: python -m pipelines.bench --child ROOT NIGHT WORKERS "
                 "(use `skyrange bench`)")
