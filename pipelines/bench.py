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

__all__ = ["TARGETS", "REFERENCE", "NIGHT_PAIRS", "PAPER_S_PER_PAIR", "run_bench",
           "cached_night"]

PAPER_S_PER_PAIR = 10.0
NIGHT_PAIRS = 1350  # a 3-hour night at the paper's cadence

#: the issues' targets (s per item on one core unless said): warm star matching per frame
#: (issue 4), differencing per pair (issue 5); end to end per pair per core, scaling, the
#: 1,350-pair night on 2 cores and peak memory per worker (issue 19: no higher than the
#: 385 MiB measured before it). Issue 8's 5 ms is for correspondence and triangulation
#: alone, without reading the pair's tables: its own bench prints it.
TARGETS: dict[str, Any] = {
    "stages": {"calibrate": 0.05, "difference": 0.06},
    "end_to_end_s_per_pair": 0.10,
    "scaling_efficiency": 0.90,
    # or, where the hardware itself allows less (two processes of the same work side by
    # side, no skyrange in between), skyrange's efficiency within this of the hardware's
    "hardware_margin": 0.05,
    "night_minutes": 2.0,
    "peak_rss_mib": 385.0,
}

#: the figures of the last recorded benchmark (``skyrange bench --record``), committed with
#: the change that moved them: each new figure is printed beside its ratio to these
REFERENCE = Path(__file__).resolve().parent.parent / "bench" / "figures.json"


def _source_digest() -> str:
    """What the simulated night depends on: the simulator's source, the frame writer and the
    header it writes (their own source, not the rest of schemas/frames.py: a faster reader
    makes the same night), and the orbit code."""
    import inspect

    from schemas.frames import FrameHeader, write_raw_frame

    here = Path(__file__).resolve().parent.parent
    files = sorted((here / "pipelines" / "simulate").rglob("*.py")) + [
        here / "geometry" / "orbits.py"]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(here).as_posix().encode())
        h.update(f.read_bytes())
    for obj in (write_raw_frame, FrameHeader):
        h.update(inspect.getsource(obj).encode())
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


def _start_child(dest: Path, night: str, workers: int) -> subprocess.Popen:
    # one thread per process (OpenCV, BLAS): "per core" means one core, and each worker of the
    # cluster is given one
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "pipelines.bench", "--child", str(dest),
                             night, str(workers)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _child_result(proc: subprocess.Popen, what: str) -> dict:
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark run {what} failed:\n{stderr}")
    run = json.loads(stdout.strip().splitlines()[-1])
    if run["error"]:
        raise RuntimeError(f"benchmark run {what}: {run['error']}")
    return run


def _measure(source: Path, night: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="skyrange-bench-") as tmp:
        dest = Path(tmp) / "archive"
        shutil.copytree(source / night, dest / night)
        return _child_result(_start_child(dest, night, workers), f"with {workers} workers")


def _measure_side_by_side(source: Path, night: str, copies: int) -> dict:
    """What the hardware allows: ``copies`` 1-worker runs of the night at once, each on its
    own copy, no cluster or scheduler between them; their pairs per second together."""
    with tempfile.TemporaryDirectory(prefix="skyrange-bench-") as tmp:
        dests = [Path(tmp) / f"archive{k}" for k in range(copies)]
        for dest in dests:
            shutil.copytree(source / night, dest / night)
        procs = [_start_child(dest, night, 1) for dest in dests]
        runs = [_child_result(p, f"{k + 1} of {copies} side by side")
                for k, p in enumerate(procs)]
    return {"seconds": [r["seconds"] for r in runs], "pairs": runs[0]["pairs"]}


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
              repeat: int = 1, side_by_side: bool = True, log=print) -> dict:
    """Measure; the dict is what ``skyrange bench --json`` prints.

    With ``repeat`` > 1 each worker count runs that many times, alternating, and the run of
    median duration stands for it (a shared or virtual machine's timings vary by 20-30 %
    from run to run); every duration is kept under ``all_seconds``. With ``side_by_side``
    and more than one worker, as many 1-worker runs as the most workers also run at once
    (:func:`_measure_side_by_side`), the same number of times: the scaling the hardware
    itself allows, against which the cluster's is judged.
    """
    root, night = cached_night(pairs, seed, scenario, cache, log=log)
    most, least = max(workers), min(workers)
    trials: dict[str, list[dict]] = {str(n): [] for n in workers}
    hardware: list[dict] = []
    for k in range(max(int(repeat), 1)):
        of = f" ({k + 1} of {repeat})" if repeat > 1 else ""
        for n in workers:
            log(f"running the night with {n} worker{'s' if n > 1 else ''}{of} ...")
            trials[str(n)].append(_measure(root, night, n))
        if side_by_side and most > 1 and least == 1:
            log(f"running {most} copies of the night side by side, 1 worker each{of} ...")
            hardware.append(_measure_side_by_side(root, night, most))
    runs = {k: sorted(v, key=lambda r: r["seconds"])[(len(v) - 1) // 2]
            for k, v in trials.items()}
    n_pairs = runs[str(least)]["pairs"]
    if not n_pairs:
        raise RuntimeError(f"benchmark night {night} in {root}: no stereo pairs were paired")
    base = runs[str(least)]
    rate = {k: n_pairs / r["seconds"] for k, r in runs.items()}
    # The fastest runs too, as timeit reports them: on a shared or virtual machine a slower run
    # is the machine's doing (other tenants), not the code's, and the medians of few runs of
    # each worker count can fall on a slow 1-worker and a fast 2-worker run or the reverse.
    best = {k: n_pairs / min(r["seconds"] for r in v) for k, v in trials.items()}
    rss = [r["driver_rss_mib"] for r in runs.values()] + [
        w for r in runs.values() for w in r["worker_rss_mib"]]
    return {
        "scenario": scenario, "seed": seed, "pairs": n_pairs, "frame_shape": _frame_shape(scenario),
        "stages": _stage_medians(base, n_pairs),
        "end_to_end_s_per_pair": base["seconds"] / n_pairs * least,
        "pairs_per_s": rate,
        "seconds": {k: r["seconds"] for k, r in runs.items()},
        "all_seconds": {k: [r["seconds"] for r in v] for k, v in trials.items()},
        "stage_seconds": {k: {name: st["seconds"] for name, st in r["stages"].items()}
                          for k, r in runs.items()},
        "scaling_efficiency": _efficiency(rate, most, least),
        "pairs_per_s_best": best,
        "scaling_efficiency_best": _efficiency(best, most, least),
        **_hardware_figures(hardware, rate[str(least)], most),
        "cluster_start_s": {k: r["cluster_start_s"] for k, r in runs.items()},
        "night_pairs": NIGHT_PAIRS,
        "night_minutes": {k: (NIGHT_PAIRS / v + runs[k]["cluster_start_s"]) / 60
                          for k, v in rate.items()},
        "peak_rss_mib": max(rss),
        "worker_rss_mib": {k: r["worker_rss_mib"] for k, r in runs.items()},
        "detections": {k: r["detections"] for k, r in runs.items()},
        "targets": TARGETS, "paper_s_per_pair": PAPER_S_PER_PAIR,
    }


def _frame_shape(scenario: str) -> list[int]:
    from pipelines.simulate import get_scenario

    sc = get_scenario(scenario)
    return [sc.height_px, sc.width_px]


def _efficiency(rate: dict[str, float], most: int, least: int) -> float | None:
    """The rate with the most workers over ``most / least`` times the rate with the least."""
    if most == least:
        return None
    return rate[str(most)] / (most / least * rate[str(least)])


def _hardware_figures(hardware: list[dict], rate_1: float, copies: int) -> dict:
    """The side-by-side runs' pairs per second (each trial: all its copies' pairs over the
    slowest copy's time; the median trial) and that rate over ``copies`` times one worker's."""
    if not hardware:
        return {"hardware_pairs_per_s": None, "hardware_efficiency": None,
                "hardware_seconds": []}
    rates = sorted(copies * h["pairs"] / max(h["seconds"]) for h in hardware)
    hw = rates[(len(rates) - 1) // 2]
    return {"hardware_pairs_per_s": hw, "hardware_efficiency": hw / (copies * rate_1),
            "hardware_seconds": [h["seconds"] for h in hardware]}


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        os.environ.setdefault("PYTHONHASHSEED", "0")
        print(json.dumps(_child(sys.argv[2], sys.argv[3], int(sys.argv[4]))))
    else:
        sys.exit("usage: python -m pipelines.bench --child ROOT NIGHT WORKERS "
                 "(use `skyrange bench`)")
