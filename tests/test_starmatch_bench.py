"""Benchmarks of star matching on full-size 2352 x 1568 frames (`make bench` prints them).

Targets (issue 4): cold <= 2 s, warm <= 50 ms per frame, rotation solve <= 5 ms. Figures are
printed, not asserted: timing depends on the machine.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from starmatch_helpers import reference_stars, write_reference_stars

from algorithms.astrometry import CalibrateConfig
from algorithms.astrometry.calibrate import (
    FrameState,
    ReferenceStars,
    SkyCache,
    calibrate_frame,
)
from algorithms.astrometry.project import reference_directions
from algorithms.astrometry.rotation import solve_rotation
from algorithms.astrometry.search import correlate_fft, correlate_sparse
from pipelines.simulate import get_scenario, simulate_night
from schemas import Archive, read_raw_frame

pytestmark = pytest.mark.bench
HELD_FOCAL = CalibrateConfig(fit_focal="no")


@pytest.fixture(scope="module")
def paper_frames(tmp_path_factory):
    archive = Archive(tmp_path_factory.mktemp("bench-paper") / "archive")
    res = simulate_night(archive, get_scenario("paper").with_(max_pairs=4, offset_px_max=300.0),
                         seed=3, workers=1)
    write_reference_stars(archive, res.night)
    frames = [read_raw_frame(archive.path("raw_frame", night=res.night, station="feleacu",
                                          frame=f"feleacu-{i:05d}")) for i in range(4)]
    region = frames[0][1].region
    stars = ReferenceStars.from_table(reference_stars(archive, res.night, region))
    calibrate_frame(*frames[0], stars)  # warm up astropy and numpy
    return frames, stars


CPU: dict[str, list[float]] = {}  # CPU seconds of the timed calls, by label


def _best_of(fn, n=3, label=None):
    """Best wall time of n calls (and the result); with ``label``, the best CPU time too
    (process_time: what the frame costs whatever else the machine is running)."""
    times, cpu, out = [], [], None
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    if label:
        CPU.setdefault(label, []).append(min(cpu))
    return min(times), out


def _cpu_ms(label):
    return 1e3 * float(np.median(CPU[label]))


def _jumped(R, dx_px, dy_px, focal_px):
    """R of a camera whose mount slipped: the image content moves by about (dx, dy) px."""
    w = np.array([-dy_px, dx_px, 0.0]) / focal_px  # small rotation about the camera's y, x
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return (np.eye(3) + K + 0.5 * K @ K) @ R


def test_bench_cold_warm_and_rotation_solve(paper_frames):
    frames, stars = paper_frames
    assert frames[0][0].shape == (1568, 2352)
    cold = []
    prior = None
    warm, jump, parts = [], [], []
    cache = SkyCache()  # as calibrate_run keeps one per run
    for image, header in frames:
        t, res = _best_of(lambda im=image, h=header: calibrate_frame(im, h, stars), label="cold")
        cold.append(t)
        assert res.row["status"] == "ok"
        if prior is not None:
            tw, resw = _best_of(lambda im=image, h=header, p=prior:
                                calibrate_frame(im, h, stars, HELD_FOCAL, p, cache=cache),
                                label="warm")
            assert resw.row["mode"] == "warm"
            warm.append(tw)
            parts.append(resw.timings)
            # a mount slip of ~60 px: beyond the first warm window (24 px), within the second
            slipped = FrameState(_jumped(prior.R, 48.0, -36.0, prior.focal_px), prior.focal_px,
                                 prior.t_mid)
            tj, resj = _best_of(lambda im=image, h=header, p=slipped:
                                calibrate_frame(im, h, stars, HELD_FOCAL, p, cache=cache),
                                label="jump")
            assert resj.row["mode"] == "warm" and resj.row["status"] == "ok"
            jump.append(tj)
        prior = FrameState(res.state.R, res.state.focal_px, res.state.t_mid)
    m = res.matches[res.matches.used]
    idx = np.searchsorted(stars.star_id, m.star_id.to_numpy())
    u = reference_directions(stars.ra_deg[idx], stars.dec_deg[idx], header.t_mid,
                             header.location)
    xy = m[["x_px", "y_px"]].to_numpy()
    t_solve, fit = _best_of(lambda: solve_rotation(u, xy, header.focal_px, 1175.5, 783.5), 20)
    sig = np.full(len(xy), 0.03)
    t_wsolve, _ = _best_of(lambda: solve_rotation(u, xy, header.focal_px, 1175.5, 783.5,
                                                  sigma_px=sig), 20)
    part = {k: 1e3 * np.median([p.get(k, 0.0) for p in parts]) for k in
            ("prepare", "warm", "result")}
    print(f"\n[bench starmatch] 2352x1568, {len(stars)} reference stars, {len(m)} used: "
          f"cold {np.median(cold):.2f} s (max {max(cold):.2f}; target <= 2 s), "
          f"warm {1e3 * np.median(warm):.0f} ms (max {1e3 * max(warm):.0f}; target <= 50 ms), "
          f"warm after a 60 px mount slip {1e3 * np.median(jump):.0f} ms "
          f"(max {1e3 * max(jump):.0f}), rotation solve {1e3 * t_solve:.2f} ms, weighted "
          f"{1e3 * t_wsolve:.2f} ms (target <= 5 ms), rms {fit.rms_px:.3f} px")
    print(f"[bench starmatch] CPU time (median of the best of 3): cold {_cpu_ms('cold'):.0f} ms, "
          f"warm {_cpu_ms('warm'):.0f} ms, warm after the slip {_cpu_ms('jump'):.0f} ms")
    print(f"[bench starmatch] warm frame, median parts: prepare (sky, noise, pyramid) "
          f"{part['prepare']:.1f} ms, search + refinement + R {part['warm']:.1f} ms, "
          f"result (WCS, tables) {part['result']:.1f} ms")


def test_bench_sparse_against_fft_correlation():
    rng = np.random.default_rng(0)
    L = rng.random((98, 147)).astype(np.float32)
    for n_stars in (20, 40, 200):
        pos = np.stack([rng.integers(-30, 177, (100, n_stars)),
                        rng.integers(-30, 128, (100, n_stars))], axis=-1)
        ts, a = _best_of(lambda p=pos: correlate_sparse(L, p, 20))
        tf, b = _best_of(lambda p=pos: correlate_fft(L, p, 20))
        assert np.allclose(a, b, atol=1e-3)
        print(f"\n[bench starmatch] coarse level 147x98, 100 angles x 41x41 shifts, "
              f"{n_stars} stars: sparse gather {1e3 * ts:.1f} ms, FFT {1e3 * tf:.1f} ms")
