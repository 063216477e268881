"""``skyrange bench --json``: the fields other tools read (issue 6), on a tiny night."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def bench_json(tmp_path_factory):
    cache = tmp_path_factory.mktemp("bench-cache")
    out = subprocess.run([sys.executable, "-m", "pipelines.cli", "bench", "--scenario", "small",
                          "--pairs", "3", "--workers", "1,2", "--repeat", "1", "--json"],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, "SKYRANGE_CACHE": str(cache)})
    return json.loads(out.stdout), out.stderr, cache


def test_bench_json_has_the_fields_other_tools_read(bench_json):
    b, _, _ = bench_json
    assert b["pairs"] == 3
    assert {"calibrate", "difference", "triangulate"} <= set(b["stages"])
    assert all(st["median_s"] > 0 for st in b["stages"].values())
    assert b["stages"]["calibrate"]["per"] == "frame" and b["stages"]["difference"]["per"] == "pair"
    assert b["end_to_end_s_per_pair"] > 0
    assert set(b["pairs_per_s"]) == {"1", "2"} and all(v > 0 for v in b["pairs_per_s"].values())
    assert 0 < b["scaling_efficiency"] < 2
    assert 0 < b["scaling_efficiency_best"] < 2 and set(b["pairs_per_s_best"]) == {"1", "2"}
    assert b["peak_rss_mib"] > 50 and len(b["worker_rss_mib"]["2"]) == 2
    assert b["targets"]["end_to_end_s_per_pair"] == 0.10


def test_bench_measures_what_the_hardware_allows_side_by_side(bench_json):
    b, _, _ = bench_json
    assert [len(s) for s in b["hardware_seconds"]] == [2]  # two 1-worker runs at once
    assert b["hardware_pairs_per_s"] > 0 and 0 < b["hardware_efficiency"] < 2


def test_bench_runs_1_and_2_workers_to_the_same_detections(bench_json):
    b, _, _ = bench_json
    assert b["detections"]["1"] == b["detections"]["2"]


def test_bench_simulates_its_night_once_and_keeps_it(bench_json):
    _, stderr, cache = bench_json
    assert "simulating" in stderr
    assert len(list((cache / "bench").iterdir())) == 1
