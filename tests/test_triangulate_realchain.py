"""Issue 8 acceptance on the REAL chain (slow; ``make test-all``): rendered frames of a
simulated night -> the whole night pipeline (pair, catalog, calibrate, difference, rematch,
predict, triangulate, report) on one process -> detections against the simulator's truth.

The paper night (seeds 1 and 2, real element sets) and eleven shortened or changed nights
(tests/triangulate_realchain.py lists them). Simulated nights are cached under
``$SKYRANGE_REALCHAIN_CACHE`` (default /tmp/skyrange-realchain): the first run simulates
them on one worker (about 35 min on a shared 2-core machine: two whole nights of 462 frames,
eleven of 84), later runs only the pipeline (under a minute when the stages are current). The
table is printed by ``.venv/bin/python tests/triangulate_realchain.py [--true-rotations]``.
"""

from __future__ import annotations

import pytest
from conftest import SHARED_TESTDATA
from triangulate_realchain import UPSTREAM, cases, default_cache, failures, run_case, table

CASES = cases()
_RESULTS: dict[str, dict] = {}


def _result(case):
    if not (SHARED_TESTDATA / "tle_2012-10-22_gnss_molniya.txt").exists():
        pytest.skip("the paper's element sets are in ../shared/testdata")
    if case.name not in _RESULTS:
        _RESULTS[case.name] = run_case(case, default_cache())
        print("\n" + table([_RESULTS[case.name]]))
    return _RESULTS[case.name]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_stereo_stage_meets_the_acceptance_given_the_candidates(case):
    """No false detection, MAE, |error| <= 2 sigma, and the detection rates counted over the
    objects that differencing found on both sides: what correspondence and triangulation
    answer for."""
    r = _result(case)
    if not (r["MEO"]["with_candidates"] or r["HEO"]["with_candidates"]):
        pytest.skip("differencing gave no object a candidate on both sides")
    assert failures(r, stereo_only=True) == []


@pytest.mark.slow
@pytest.mark.parametrize("case", [
    pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=UPSTREAM[c.name]))
    if c.name in UPSTREAM else c for c in CASES], ids=lambda c: c.name)
def test_night_meets_the_acceptance_end_to_end(case):
    """The detection rates over every object in both fields, whatever stage lost it."""
    assert failures(_result(case)) == []
