"""End-to-end night benchmark (``make bench``), issue 6: at least 100 full-size pairs (the whole
paper night, 231 pairs, and its first 100).

Prints (through :mod:`pipelines.bench`, the code behind ``skyrange bench``) the median time
per frame or pair of each stage, seconds per pair per core, the throughput with 1 and 2
workers and the scaling efficiency, and the peak memory of every process, each beside its
target and the paper's 10 s per pair. The assertions are only that the runs succeed and
agree; the figures are for reading.
"""

from __future__ import annotations

import pytest

from pipelines.bench import format_bench, run_bench

pytestmark = pytest.mark.bench


@pytest.mark.parametrize("pairs", [300, 100])
def test_bench_night_end_to_end(pairs):
    b = run_bench(pairs, seed=11, scenario="paper", workers=(1, 2), repeat=3)
    print("\n" + format_bench(b))
    assert b["pairs"] >= 100
    assert b["detections"]["1"] == b["detections"]["2"]
