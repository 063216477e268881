"""End-to-end night benchmark (``make bench``), issue 6: at least 100 full-size pairs.

Prints, for 1 worker (no dask) and a 2-worker LocalCluster: time per stage, seconds per pair
per core, the scaling efficiency from 1 to 2 workers, and the peak memory of the workers.
Targets: <= 0.25 s per pair per core, >= 80 % efficiency, < 1.5 GiB per worker.
"""

from __future__ import annotations

import resource
import shutil
import subprocess
import sys
import time

import pytest

from pipelines.executors import make_executor
from pipelines.night import run_nights
from pipelines.simulate import get_scenario, simulate_night
from schemas import Archive

pytestmark = pytest.mark.bench

PAIRS = 100


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@pytest.fixture(scope="module")
def night_100(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench-night")
    archive = Archive(root / "source")
    sc = get_scenario("paper").with_(max_pairs=PAIRS)
    result = simulate_night(archive, sc, seed=11, workers=2)
    return archive, result.night, result.pairs


def _copy(archive: Archive, night: str, dest) -> Archive:
    out = Archive(dest)
    shutil.copytree(archive.night_dir(night), out.night_dir(night))
    return out


_SERIAL = """
import json, resource, sys, time
from pipelines.night import run_nights
from schemas import Archive
t0 = time.perf_counter()
(report,) = run_nights(Archive(sys.argv[1]), [sys.argv[2]])
print(json.dumps({"seconds": time.perf_counter() - t0, "error": report.error,
                  "stages": {r.stage: r.seconds for r in report.results},
                  "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def test_bench_night_end_to_end(night_100, tmp_path):
    import json

    archive, night, pairs = night_100
    assert pairs >= 100
    one = _copy(archive, night, tmp_path / "one")
    out = subprocess.run([sys.executable, "-c", _SERIAL, str(one.root), night], check=True,
                         capture_output=True, text=True)
    serial = json.loads(out.stdout.strip().splitlines()[-1])
    assert serial["error"] is None

    two = _copy(archive, night, tmp_path / "two")
    with make_executor(workers=2, start_now=True) as executor:
        t0 = time.perf_counter()
        (report,) = run_nights(two, [night], executor=executor)
        parallel_s = time.perf_counter() - t0
        worker_rss = (executor.client.run(_peak_rss_mib) if executor.client else {})
    assert report.error is None
    stages2 = {r.stage: r.seconds for r in report.results}

    per_pair_core = serial["seconds"] / pairs
    efficiency = serial["seconds"] / (2 * parallel_s)
    print(f"\nBENCH night end to end: {pairs} full-size pairs (2352 x 1568)")
    print("  stage          1 worker    2 workers")
    for stage, secs in serial["stages"].items():
        print(f"  {stage:12s} {secs:9.2f} s {stages2.get(stage, float('nan')):9.2f} s")
    print(f"  total        {serial['seconds']:9.2f} s {parallel_s:9.2f} s")
    print(f"  per pair per core: {per_pair_core:.3f} s (target 0.25 s; paper 10 s)")
    print(f"  scaling efficiency 1 -> 2 workers: {efficiency:.0%} (target 80 %)")
    print(f"  peak memory: serial process {serial['rss_mib']:.0f} MiB, dask workers "
          + ", ".join(f"{v:.0f} MiB" for v in worker_rss.values()) + " (target < 1536 MiB)")
    print(f"  a 1,350-pair night on 2 cores: about {parallel_s / pairs * 1350 / 60:.1f} min")
