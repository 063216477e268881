"""Differencing acceptance over many simulated nights (slow), and the benchmark (bench).

Inputs: the truth stand-in (tests/_truth_calibration.py) and the real star matching stage
(``catalog`` + ``calibrate``). Satellites at 15-65 DNU on a 5 DNU sky, one pass per night.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pandas as pd
import pytest
from _truth_calibration import common_field, score_candidates, write_truth_calibration

from algorithms.diffim import difference_pair
from pipelines.runner import ArchiveIO, run_stage
from pipelines.simulate import get_scenario, simulate_night
from pipelines.simulate.scenario import PAPER_PASSES
from schemas import Archive, read_table
from stages import STAGES
from stages.difference import DifferenceConfig, DifferenceStage
from stages.pair import PairStage

BRIGHTNESS = [15, 20, 25, 30, 40, 50, 65]
SEEDS = range(100, 120)


def _night(root, scenario: str, seed: int, source: str) -> tuple[Archive, str]:
    arch = Archive(root)
    sc = get_scenario(scenario)
    b = BRIGHTNESS[seed % len(BRIGHTNESS)]
    if scenario == "paper":
        p = PAPER_PASSES[seed % len(PAPER_PASSES)]
        sc = sc.with_(passes=(dataclasses.replace(p, brightness_dnu=b),), max_pairs=5)
    else:
        sc = sc.with_(passes=tuple(dataclasses.replace(p, brightness_dnu=b) for p in sc.passes))
    night = simulate_night(arch, sc, seed=seed, workers=2).night
    run_stage(PairStage(), arch, night)
    if source == "truth":
        write_truth_calibration(arch, night, seed=seed)
    else:
        run_stage(STAGES["catalog"](), arch, night)
        run_stage(STAGES["calibrate"](), arch, night)
    return arch, night


def _sweep(tmp_path, scenario, source, config=None):
    streaks, cands, pairs = [], [], []
    size = (2352, 1568) if scenario == "paper" else (1176, 784)
    for seed in SEEDS:
        arch, night = _night(tmp_path / f"{scenario}-{seed}", scenario, seed, source)
        run_stage(DifferenceStage(config), arch, night)
        dp = read_table("difference_pairs", arch.path("difference_pairs", night=night))
        c = read_table("candidates", arch.path("candidates", night=night)).to_pandas()
        truth = read_table("truth_objects", arch.path("truth_objects", night=night))
        dp = dp.to_pandas()
        s, cc = score_candidates(c, truth.to_pandas())
        s["common"] = common_field(s, dp, *size)
        for t in (s, cc, dp):
            t["seed"] = seed
        streaks.append(s)
        cands.append(cc)
        pairs.append(dp)
    return pd.concat(streaks), pd.concat(cands), pd.concat(pairs)


def _figures(S, C, P, stereo=True):
    ok = P[P.status == "ok"]
    frames = pd.MultiIndex.from_tuples([(r.seed, r.pair_id, side) for r in ok.itertuples()
                                        for side in ("left", "right")])
    false = C[~C.is_satellite].groupby(["seed", "pair_id", "side"]).size()
    usable = S.visible & (S.common if stereo else S.pair_id.isin(ok.pair_id))
    v20 = S[usable & (S.brightness_dnu >= 20)]
    d = S[S.detected]
    long = d[(d.length_px >= 30) & (d.detected_length_px >= 30)]
    f = {"pairs": len(P), "pairs_ok": len(ok), "streaks_visible": int(S.visible.sum()),
         "streaks_usable": int(usable.sum()), "recall_ge20": float(v20.detected.mean()),
         "recall_ge20_left": float(v20[v20.side == "left"].detected.mean()),
         "recall_ge20_right": float(v20[v20.side == "right"].detected.mean()),
         "n_ge20": len(v20),
         "recall_15_20": float(S[usable & (S.brightness_dnu >= 15)
                                 & (S.brightness_dnu < 20)].detected.mean()),
         "false_per_frame_median": float(false.reindex(frames, fill_value=0).median()),
         "false_per_frame_mean": float(false.reindex(frames, fill_value=0).mean()),
         "angle_within_1deg": float((long.angle_err_deg.abs() < 1).mean()),
         "angle_max_deg": float(long.angle_err_deg.abs().max()),
         "centroid_within_1px": float((d.centroid_err_px < 1).mean()),
         "centroid_median_px": float(d.centroid_err_px.median()),
         "centroid_max_px": float(d.centroid_err_px.max()),
         "transform_rms_median_px": float(P.transform_rms_px.median())}
    return f


@pytest.mark.slow
@pytest.mark.parametrize("source", ["truth", "calibrate"])
@pytest.mark.parametrize("scenario", ["small", "paper"])
def test_acceptance_over_20_seeds(tmp_path, scenario, source):
    S, C, P = _sweep(tmp_path, scenario, source)
    f = _figures(S, C, P)
    print(f"\ndifference {scenario} ({source} calibration), stereo: {f}")
    assert f["recall_ge20"] >= 0.95
    assert f["recall_ge20_left"] >= 0.95 and f["recall_ge20_right"] >= 0.95
    assert f["false_per_frame_median"] <= 3
    assert f["angle_within_1deg"] >= 0.95
    assert f["centroid_within_1px"] >= 0.95


@pytest.mark.slow
def test_running_average_mode_over_20_seeds(tmp_path):
    S, C, P = _sweep(tmp_path, "small", "truth", DifferenceConfig(mode="running_average"))
    f = _figures(S, C, P, stereo=False)
    print(f"\ndifference small (truth calibration), running average: {f}")
    assert f["recall_ge20"] >= 0.9
    assert f["false_per_frame_median"] <= 3


@pytest.mark.bench
def test_bench_full_size_pair(tmp_path):
    """Both sides of a 2352 x 1568 uint8 pair, registration included (inputs in memory)."""
    import cv2

    arch, night = _night(tmp_path / "bench", "paper", 1, "truth")
    stage = DifferenceStage()
    inp = stage.gather(ArchiveIO(stage, arch, night), "feleacu-00002__marisel-00002")
    assert inp.images["left"].shape == (1568, 2352) and inp.images["left"].dtype == np.uint8
    threads = cv2.getNumThreads()
    for n in (threads, 1):
        cv2.setNumThreads(n)
        difference_pair(inp, stage.config)
        ts = []
        for _ in range(30):
            t0 = time.perf_counter()
            row, _, _ = difference_pair(inp, stage.config)
            ts.append(time.perf_counter() - t0)
        assert row["status"] == "ok"
        print(f"\ndifference, 2352x1568 uint8 pair, both sides, opencv threads={n}: "
              f"min {1e3 * min(ts):.1f} ms, median {1e3 * np.median(ts):.1f} ms per pair "
              f"(target <= 60 ms)")
    cv2.setNumThreads(threads)
