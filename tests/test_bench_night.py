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

from pipelines.bench import run_bench
from pipelines.bench_report import format_bench, read_reference

pytestmark = pytest.mark.bench


@pytest.mark.parametrize("pairs", [300, 100])
def test_bench_night_end_to_end(pairs):
    b = run_bench(pairs, seed=11, scenario="paper", workers=(1, 2), repeat=3)
    print("\n" + format_bench(b, read_reference()))
    assert b["pairs"] >= 100
    assert b["detections"]["1"] == b["detections"]["2"]


def test_bench_a_3_hour_night_of_1350_pairs_on_2_workers():
    """Issue 19: a real night's length (3 hours at the paper's 8 s cadence), on 2 cores."""
    b = run_bench(1350, seed=11, scenario="night3h", workers=(2,), repeat=1,
                  side_by_side=False)
    print("\n" + format_bench(b, read_reference()))
    assert b["pairs"] >= 1300
