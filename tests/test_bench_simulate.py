"""Simulator benchmarks (``make bench``): print the figures; targets from issue 9."""

from __future__ import annotations

import time

import pytest

from pipelines.simulate import get_scenario, simulate_night
from schemas import Archive

pytestmark = pytest.mark.bench


@pytest.mark.parametrize("name,target_s", [("small", 30.0), ("paper", 600.0)])
def test_bench_simulate(tmp_path, name, target_s):
    t0 = time.perf_counter()
    result = simulate_night(Archive(tmp_path), get_scenario(name), seed=0, workers=2)
    seconds = time.perf_counter() - t0
    print(f"\nBENCH simulate {name}: {result.frames} frames ({result.pairs} pairs) in "
          f"{seconds:.1f} s on 2 workers = {seconds / result.frames:.3f} s/frame "
          f"(target {target_s:.0f} s)")
    assert seconds < target_s
