"""Blind solve (issue 15): pattern hashing against an index of the catalog's brightest stars.

Frames are made from seeded synthetic skies: stars on a cap (or the whole sphere) with
numbers rising x2.8 per magnitude and 11.6 stars per square degree brighter than mag 10 (the
all-sky average of ~480,000 stars to G 10), projected through a known TAN pointing, with
0.3 px position noise, 20 % of the stars lost, 10 false sources among the brightest and the
brightness ranks shuffled by 0.3 mag. Where ../shared/testdata/real is present, two real
frames are solved too: each against a catalog made from another frame of the same field
through that frame's own plate solution.
"""

from __future__ import annotations

import functools
import os
import time
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from astropy.wcs import WCS

from algorithms.astrometry.asterism import extract_sources
from algorithms.astrometry.blind import (
    BlindSolution,
    PatternIndex,
    build_index,
    index_key,
    solution_rotation,
    solution_wcs,
    solve_blind,
)
from algorithms.astrometry.refine import image_noise
from geometry import radec_to_unit, rotation_angle_between

W, H, F = 2352, 1568, 79_800.0  # the paper's sensor and focal length (px)
FOV = (np.degrees(W / F), np.degrees(H / F))
PER_DEG2_MAG10 = 11.6
SLOPE = 0.45  # log10 N(<m) per magnitude
# what a solution must get right
POINTING_PX, ROLL_DEG, FOCAL_REL = 5.0, 0.1, 0.005

REAL = Path(__file__).resolve().parents[2] / "shared" / "testdata" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="../shared/testdata/real is absent "
                                                          "(real frames are not in the repo)")


# --- synthetic skies and frames ---------------------------------------------------------------

def magnitudes(rng, n, lo=-1.0, hi=12.0):
    """N(<m) proportional to 10**(SLOPE m) on [lo, hi]."""
    a, b = 10 ** (SLOPE * lo), 10 ** (SLOPE * hi)
    return np.log10(a + rng.random(n) * (b - a)) / SLOPE


def cap_area_deg2(radius_deg):
    return 2 * np.pi * (1 - np.cos(np.radians(radius_deg))) * np.degrees(1) ** 2


def on_cap(rng, n, ra0, dec0, radius_deg):
    """``n`` directions uniform on the cap of ``radius_deg`` around (ra0, dec0): ra, dec."""
    cz = 1 - rng.random(n) * (1 - np.cos(np.radians(radius_deg)))
    phi = rng.random(n) * 2 * np.pi
    local = np.stack([np.sqrt(1 - cz**2) * np.cos(phi), np.sqrt(1 - cz**2) * np.sin(phi), cz], 1)
    u = local @ solution_rotation(truth(ra0, dec0, 0.0))  # rows: the cap's axes in ICRS
    return (np.degrees(np.arctan2(u[:, 1], u[:, 0])) % 360,
            np.degrees(np.arcsin(np.clip(u[:, 2], -1, 1))))


def cap_stars(seed, ra0, dec0, radius_deg, mag_max=12.0):
    """Stars of the synthetic sky on a cap around (ra0, dec0): (ra, dec, mag)."""
    rng = np.random.default_rng(seed)
    n = rng.poisson(PER_DEG2_MAG10 * 10 ** (SLOPE * (mag_max - 10)) * cap_area_deg2(radius_deg))
    return *on_cap(rng, n, ra0, dec0, radius_deg), magnitudes(rng, n, hi=mag_max)


def truth(ra0, dec0, roll, f=F, mirrored=False):
    return BlindSolution(ra0, dec0, roll, f, mirrored, 0, None, None, 0.0)


def project(sol, ra, dec, width, height):
    """Pixels (N, 2) of stars through a solution's camera; NaN behind it."""
    c = radec_to_unit(np.radians(ra), np.radians(dec)) @ solution_rotation(sol).T
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = np.stack([(width - 1) / 2 + sol.focal_px * c[:, 0] / c[:, 2],
                       (height - 1) / 2 + sol.focal_px * c[:, 1] / c[:, 2]], 1)
    xy[c[:, 2] <= 0] = np.nan
    return xy


def observe(seed, ra, dec, mag, sol, width=W, height=H, *, n=60, noise_px=0.3, lost=0.2,
            n_false=10, jitter_mag=0.3):
    """The ``n`` brightest sources of a frame (brightest first) and the catalog row of each
    (-1: a false source)."""
    rng = np.random.default_rng(seed)
    xy = project(sol, ra, dec, width, height)
    inside = np.flatnonzero((xy[:, 0] >= 0) & (xy[:, 0] <= width - 1) & (xy[:, 1] >= 0)
                            & (xy[:, 1] <= height - 1))
    seen = inside[rng.random(len(inside)) >= lost]
    pts = xy[seen] + rng.normal(0, noise_px, (len(seen), 2))
    m = mag[seen] + rng.normal(0, jitter_mag, len(seen))
    # false sources (hot pixels, satellites, ...) among the brightest thirty
    fake = rng.uniform(0, 1, (n_false, 2)) * [width - 1, height - 1]
    fake_m = rng.uniform(m.min(), np.sort(m)[min(29, len(m) - 1)], n_false)
    pts, m = np.vstack([pts, fake]), np.r_[m, fake_m]
    row = np.r_[seen, np.full(n_false, -1)]
    order = np.argsort(m, kind="stable")[:n]
    return pts[order], row[order]


def pixel_error(sol, ref, width=W, height=H):
    """Largest distance (px) over the frame between where ``ref`` and ``sol`` see a sky
    direction (a grid of the reference's pixels, unprojected and seen through ``sol``)."""
    gx, gy = np.meshgrid(np.linspace(0, width - 1, 5), np.linspace(0, height - 1, 5))
    R = solution_rotation(ref)
    c = np.stack([(gx.ravel() - (width - 1) / 2) / ref.focal_px,
                  (gy.ravel() - (height - 1) / 2) / ref.focal_px, np.ones(gx.size)], 1)
    u = c @ R  # ICRS directions (rows): R^T c
    ra, dec = np.degrees(np.arctan2(u[:, 1], u[:, 0])), np.degrees(
        np.arcsin(u[:, 2] / np.linalg.norm(u, axis=1)))
    xy = project(sol, ra, dec, width, height)
    return float(np.max(np.hypot(xy[:, 0] - gx.ravel(), xy[:, 1] - gy.ravel())))


def centre_error_px(sol, ref):
    a = radec_to_unit(*np.radians([sol.ra_deg, sol.dec_deg]))
    b = radec_to_unit(*np.radians([ref.ra_deg, ref.dec_deg]))
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b) * ref.focal_px)


def roll_error_deg(sol, ref):
    return float(abs((sol.roll_deg - ref.roll_deg + 180) % 360 - 180))


def assert_recovers(sol, ref, width=W, height=H):
    assert sol is not None, "no solution"
    assert sol.mirrored == ref.mirrored
    assert centre_error_px(sol, ref) < POINTING_PX
    assert roll_error_deg(sol, ref) < ROLL_DEG
    assert abs(sol.focal_px / ref.focal_px - 1) < FOCAL_REL
    assert pixel_error(sol, ref, width, height) < POINTING_PX


@functools.cache
def sky(ra0, dec0, fov=FOV, seed=15, radius_deg=6.0):
    """A synthetic sky around (ra0, dec0) to mag 12 and the index of all of it (the index
    picks the brightest stars of each cell itself)."""
    ra, dec, mag = cap_stars(seed, ra0, dec0, radius_deg)
    return ra, dec, mag, build_index(ra, dec, mag, fov_deg=fov)


def solve_at(ra0, dec0, roll, *, focal_guess=F, mirrored=False, seed=1, sky_at=None,
             width=W, height=H, f=F, fov=FOV):
    ra, dec, mag, index = sky(*(sky_at or (ra0, dec0)), fov=fov)
    ref = truth(ra0, dec0, roll, f, mirrored)
    xy, rows = observe(seed, ra, dec, mag, ref, width, height)
    return solve_blind(xy, width, height, index, focal_px=focal_guess), ref, xy, rows


# --- solving ------------------------------------------------------------------------------------

@pytest.mark.parametrize("guess", [1.05, 0.95], ids=["5pc-long", "5pc-short"])
def test_a_focal_guess_5_percent_off_either_way_is_recovered(guess):
    sol, ref, _, _ = solve_at(30.0, 40.0, 33.0, focal_guess=F * guess, sky_at=(31.5, 38.0))
    assert_recovers(sol, ref)


def test_a_mirrored_camera_is_found_and_reported():
    sol, ref, _, _ = solve_at(30.0, 40.0, 250.0, mirrored=True, seed=2, sky_at=(31.5, 38.0))
    assert_recovers(sol, ref)
    assert np.linalg.det(solution_rotation(sol)) < 0


@pytest.mark.parametrize("roll", [0.0, 91.0, 179.5, 300.0])
def test_any_roll_is_recovered(roll):
    sol, ref, _, _ = solve_at(28.0, 43.0, roll, seed=int(roll) + 3, sky_at=(31.5, 38.0))
    assert_recovers(sol, ref)


def test_a_field_on_the_pole_is_recovered():
    # the pole is inside the frame: compare cameras, not the position angle of north
    sol, ref, _, _ = solve_at(123.0, 89.9, 40.0, seed=4, sky_at=(0.0, 90.0))
    assert sol is not None and sol.mirrored == ref.mirrored
    assert pixel_error(sol, ref) < POINTING_PX
    assert np.degrees(rotation_angle_between(solution_rotation(sol),
                                             solution_rotation(ref))) < ROLL_DEG


def test_a_field_across_ra_0_is_recovered():
    sol, ref, _, _ = solve_at(0.2, -20.0, 140.0, seed=5, sky_at=(358.0, -18.0))
    assert_recovers(sol, ref)
    assert 0.0 <= sol.ra_deg < 360.0 and abs((sol.ra_deg - 0.2 + 180) % 360 - 180) < 0.01


def test_a_700_pixel_square_frame_of_2_degrees_is_recovered():
    f = 20_000.0  # 10.3 arcsec/px, like the PANOPTES frame of testdata/real
    fov = (np.degrees(700 / f),) * 2
    sol, ref, _, _ = solve_at(300.0, 45.0, 75.0, focal_guess=f * 1.04, seed=6, width=700,
                              height=700, f=f, fov=fov, sky_at=(302.0, 44.0))
    assert_recovers(sol, ref, 700, 700)


def test_the_matched_sources_are_the_stars_that_made_them():
    sol, ref, xy, rows = solve_at(30.0, 40.0, 10.0, seed=7, sky_at=(31.5, 38.0))
    assert sol.n_matched == len(sol.matched_source_index) == len(sol.matched_star_index) >= 10
    assert np.array_equal(rows[sol.matched_source_index], sol.matched_star_index)
    assert sol.rms_px < 1.0 and sol.log10_false_alarm < -9


def test_only_false_sources_give_no_solution():
    *_, index = sky(31.5, 38.0)
    rng = np.random.default_rng(8)
    xy = rng.uniform(0, 1, (60, 2)) * [W - 1, H - 1]
    assert solve_blind(xy, W, H, index, focal_px=F) is None


def test_a_frame_far_from_the_index_field_size_is_refused_with_a_hint():
    *_, index = sky(31.5, 38.0)
    with pytest.raises(ValueError, match="build an index for this field size"):
        solve_blind(np.zeros((10, 2)), W, H, index, focal_px=F / 3)


def test_a_spent_time_budget_gives_none():
    ra, dec, mag, index = sky(31.5, 38.0)
    xy, _ = observe(9, ra, dec, mag, truth(30.0, 40.0, 0.0))
    assert solve_blind(xy, W, H, index, focal_px=F, time_budget_s=0.0) is None


# --- the solution's conventions ---------------------------------------------------------------

def test_solution_wcs_maps_pixels_as_the_camera_model_does():
    for mirrored in (False, True):
        sol = truth(83.0, -5.0, 57.0, F, mirrored)
        w = WCS(fits.Header(solution_wcs(sol, W, H)))
        x, y = np.array([0.0, 100.0, W - 1.0, 1500.0]), np.array([0.0, 1400.0, 10.0, 800.0])
        ra, dec = w.all_pix2world(x, y, 0)
        xy = project(sol, ra, dec, W, H)
        assert np.allclose(xy, np.stack([x, y], 1), atol=1e-6)
        assert (np.linalg.det(w.wcs.cd) < 0) == mirrored


def test_roll_is_the_position_angle_of_the_image_y_axis():
    sol = truth(10.0, 20.0, 90.0)  # +y towards the east: RA grows with the row
    xy = project(sol, np.array([10.0, 10.01]), np.array([20.0, 20.0]), W, H)
    assert xy[1, 1] - xy[0, 1] > 10 and abs(xy[1, 0] - xy[0, 0]) < 0.01  # (a parallel curves)


# --- the index --------------------------------------------------------------------------------

def test_save_and_load_round_trip(tmp_path):
    ra, dec, mag, index = sky(31.5, 38.0)
    path = index.save(tmp_path / "cache" / f"{index.key}.npz")
    again = PatternIndex.load(path)
    assert again.key == index.key and again.params == index.params
    for name in ("star_row", "star_ra_deg", "star_dec_deg", "star_mag", "quads", "keys"):
        assert np.array_equal(getattr(again, name), getattr(index, name))
    xy, _ = observe(10, ra, dec, mag, truth(30.0, 40.0, 5.0))
    a = solve_blind(xy, W, H, index, focal_px=F)
    b = solve_blind(xy, W, H, again, focal_px=F)
    assert (a.ra_deg, a.dec_deg, a.roll_deg, a.focal_px) == (b.ra_deg, b.dec_deg, b.roll_deg,
                                                             b.focal_px)


def test_save_replaces_a_file_whole_and_leaves_no_temporary(tmp_path, monkeypatch):
    *_, index = sky(31.5, 38.0)
    path = tmp_path / "index.npz"
    path.write_bytes(b"old")
    index.save(path)
    assert PatternIndex.load(path).key == index.key
    assert os.listdir(tmp_path) == ["index.npz"]

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError):
        index.save(path)
    assert PatternIndex.load(path).key == index.key and os.listdir(tmp_path) == ["index.npz"]


def test_a_changed_catalog_or_parameter_changes_the_content_key():
    ra, dec, mag, index = sky(31.5, 38.0)
    assert index.key == index_key(ra, dec, mag, fov_deg=FOV)
    moved = dec.copy()
    moved[17] += 1e-6
    assert index_key(ra, moved, mag, fov_deg=FOV) != index.key
    assert index_key(ra, dec, mag + 0.01, fov_deg=FOV) != index.key
    assert index_key(ra[:-1], dec[:-1], mag[:-1], fov_deg=FOV) != index.key
    assert index_key(ra, dec, mag, fov_deg=(FOV[0], FOV[1] * 1.01)) != index.key
    assert index_key(ra, dec, mag, fov_deg=FOV, pattern_per_cell=5) != index.key


def test_the_index_uses_the_brightest_stars_whatever_the_catalog_depth():
    ra, dec, mag = cap_stars(11, 200.0, 10.0, 4.0, mag_max=13.0)
    deep = build_index(ra, dec, mag, fov_deg=FOV)
    bright = np.flatnonzero(mag < 11.5)
    shallow = build_index(ra[bright], dec[bright], mag[bright], fov_deg=FOV)
    # the pattern stars of both are nearly all the same stars, brighter than mag ~10.5
    pat_deep = deep.star_row[np.unique(deep.quads)]
    pat_shallow = bright[shallow.star_row[np.unique(shallow.quads)]]
    assert len(np.intersect1d(pat_deep, pat_shallow)) > 0.95 * len(pat_deep)
    assert np.median(mag[pat_deep]) < 10.0


def test_unknown_index_parameters_are_named():
    with pytest.raises(TypeError, match="pattern_per_sell"):
        index_key([0.0], [0.0], [1.0], fov_deg=FOV, pattern_per_sell=3)


# --- real frames --------------------------------------------------------------------------------

def real_sources(path: Path, n: int = 60):
    """Centroids (full-frame pixels, brightest first) and peak signals of the brightest
    sources of a raw Bayer frame: extracted on its 2 x 2 binned luminance."""
    with fits.open(path) as hdul:
        hdu = next(h for h in hdul if h.data is not None)
        data, header = np.asarray(hdu.data, np.float32), hdu.header
    Hh, Ww = data.shape[0] // 2 * 2, data.shape[1] // 2 * 2
    img = data[:Hh, :Ww].reshape(Hh // 2, 2, Ww // 2, 2).sum(axis=(1, 3))
    bg, noise = image_noise(img)
    peaks = extract_sources(img, bg, noise, max_sources=n).astype(int)
    xy, flux = [], []
    for x, y in peaks:
        win = np.clip(img[y - 2:y + 3, x - 2:x + 3] - bg, 0, None)
        gy, gx = np.mgrid[-2:3, -2:3]
        xy.append((x + (win * gx).sum() / win.sum(), y + (win * gy).sum() / win.sum()))
        flux.append(win.sum())
    xy = np.asarray(xy) * 2 + 0.5  # binned pixel k covers full pixels 2k and 2k + 1
    return xy, np.asarray(flux), header, data.shape


def real_index(xy, flux, wcs, shape, focal_px, seed=16):
    """An index of the stars of a frame (placed on the sky by its own WCS) among random
    stars of the same density all around it (none on the frame itself)."""
    ra, dec = wcs.all_pix2world(xy[:, 0], xy[:, 1], 0)
    mag = 6.0 - 2.5 * np.log10(flux / flux.max())
    c_ra, c_dec = (float(v[0]) for v in wcs.all_pix2world([(shape[1] - 1) / 2],
                                                           [(shape[0] - 1) / 2], 0))
    frame_deg2 = shape[0] * shape[1] / focal_px**2 * np.degrees(1) ** 2
    rng = np.random.default_rng(seed)
    fra, fdec = on_cap(rng, int(len(ra) / frame_deg2 * cap_area_deg2(6.0)), c_ra, c_dec, 6.0)
    far = (np.degrees(np.arccos(np.clip(radec_to_unit(np.radians(fra), np.radians(fdec))
                                        @ radec_to_unit(*np.radians([c_ra, c_dec])), -1, 1)))
           > 0.6 * np.degrees(np.hypot(*shape) / focal_px))
    fov = (np.degrees(shape[1] / focal_px), np.degrees(shape[0] / focal_px))
    return build_index(np.r_[ra, fra[far]], np.r_[dec, fdec[far]],
                       np.r_[mag, rng.uniform(mag.min(), mag.max(), int(far.sum()))],
                       fov_deg=fov)


def check_against_wcs(sol, wcs, shape, tol_px):
    assert sol is not None, "no solution"
    h, w = shape
    ra, dec = wcs.all_pix2world([(w - 1) / 2, (w - 1) / 2], [(h - 1) / 2, (h - 1) / 2 + 50], 0)
    ref_scale = np.sqrt(abs(np.linalg.det(wcs.pixel_scale_matrix)))
    ref = BlindSolution(float(ra[0]), float(dec[0]), 0.0, 1 / np.radians(ref_scale),
                        bool(np.linalg.det(wcs.pixel_scale_matrix) < 0), 0, None, None, 0.0)
    assert sol.mirrored == ref.mirrored
    assert centre_error_px(sol, ref) < tol_px
    # the position angle of +y, from the frame's own WCS
    a, d = np.radians(ra), np.radians(dec)
    pa = np.degrees(np.arctan2(np.sin(a[1] - a[0]) * np.cos(d[1]),
                               np.cos(d[0]) * np.sin(d[1])
                               - np.sin(d[0]) * np.cos(d[1]) * np.cos(a[1] - a[0])))
    assert abs((sol.roll_deg - pa + 180) % 360 - 180) < 0.1
    assert abs(sol.focal_px / ref.focal_px - 1) < FOCAL_REL


@needs_real
def test_a_real_seestar_frame_is_solved_against_its_neighbour_frame():
    """Two plate-solved (ASTAP) frames of NGC 7023, 11 s apart: the stars of the first,
    placed by its solution, index the second, solved blind and checked against its own
    solution."""
    a, b = sorted((REAL / "seestar").glob("*20240730-22*.fit"))[:2]
    xy_a, flux_a, hdr_a, shape = real_sources(a)
    xy_b, _, hdr_b, _ = real_sources(b)
    f_lens = hdr_b["FOCALLEN"] / (hdr_b["XPIXSZ"] * 1e-3)  # lens data: 250 mm, 2.9 um
    index = real_index(xy_a, flux_a, WCS(hdr_a), shape, f_lens)
    sol = solve_blind(xy_b, shape[1], shape[0], index, focal_px=f_lens)
    check_against_wcs(sol, WCS(hdr_b), shape, tol_px=3.0)


@needs_real
@pytest.mark.filterwarnings("ignore::astropy.wcs.FITSFixedWarning")  # MJD-OBS from DATE-OBS
def test_a_real_panoptes_frame_is_solved_against_the_solved_frame():
    """The PANOPTES DSLR's unsolved frame (its mount 1.9 deg off), against the stars of the
    frame taken 128 s later and placed by astrometry.net's TAN-SIP solution; the frames
    differ by a ~2 px drift of the mount."""
    xy_s, flux_s, hdr_s, shape = real_sources(REAL / "pocs" / "solved.fits.fz")
    xy_u, _, _, _ = real_sources(REAL / "pocs" / "unsolved.fits")
    wcs = WCS(hdr_s)
    f_true = 1 / np.radians(np.sqrt(abs(np.linalg.det(wcs.pixel_scale_matrix))))
    index = real_index(xy_s, flux_s, wcs, shape, f_true)
    sol = solve_blind(xy_u, shape[1], shape[0], index, focal_px=f_true * 1.04)
    check_against_wcs(sol, wcs, shape, tol_px=5.0)


# --- benchmark ----------------------------------------------------------------------------------

@pytest.mark.bench
def test_bench_blind_solve_all_sky(tmp_path):
    """Index of an all-sky catalog of 480,000 stars (mag < 10) for the paper's 2352 x 1568
    frames, and the blind solve of 10 frames (median) against the 2 s target."""
    rng = np.random.default_rng(20121022)
    n = 480_000
    ra = rng.uniform(0, 360, n)
    dec = np.degrees(np.arcsin(rng.uniform(-1, 1, n)))
    mag = magnitudes(rng, n, hi=10.0)
    t, c = time.perf_counter(), time.process_time()
    index = build_index(ra, dec, mag, fov_deg=FOV)
    build_s, build_cpu = time.perf_counter() - t, time.process_time() - c
    path = index.save(tmp_path / "allsky.npz")
    t = time.perf_counter()
    index = PatternIndex.load(path)
    index.star_tree  # noqa: B018 (built on first use: part of loading)
    load_s = time.perf_counter() - t
    print(f"\nblind index, all-sky {n} stars (mag < 10), field {FOV[0]:.2f} x {FOV[1]:.2f} "
          f"deg: {index.n_pattern_stars} pattern stars, {len(index.star_row)} index stars, "
          f"{len(index)} quads; build {build_s:.1f} s ({build_cpu:.1f} s CPU), "
          f"{path.stat().st_size / 1e6:.0f} MB on disk, load {load_s:.2f} s")
    times, cpu, errs = [], [], []
    for k in range(10):
        a0, d0 = rng.uniform(0, 360), np.degrees(np.arcsin(rng.uniform(-1, 1)))
        ref = truth(a0, d0, rng.uniform(0, 360), F, bool(k % 2))
        # the frame goes deeper than the catalog: stars of mag 10-12 around the field
        fra, fdec, fmag = cap_stars(k, a0, d0, 1.2)
        deep = fmag >= 10
        xy, _ = observe(k, np.r_[ra, fra[deep]], np.r_[dec, fdec[deep]],
                        np.r_[mag, fmag[deep]], ref)
        t, c = time.perf_counter(), time.process_time()
        sol = solve_blind(xy, W, H, index, focal_px=F * (1.05, 0.95)[k % 2])
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        errs.append(pixel_error(sol, ref) if sol is not None else np.inf)
    t = time.perf_counter()
    none = solve_blind(rng.uniform(0, 1, (60, 2)) * [W - 1, H - 1], W, H, index, focal_px=F)
    false_s = time.perf_counter() - t
    print(f"blind solve, 2352 x 1568, focal 5 % off: median {np.median(times):.3f} s "
          f"({np.median(cpu):.3f} s CPU), max {np.max(times):.3f} s (target 2 s); "
          f"{np.sum(np.isfinite(errs))}/10 solved, worst error {np.max(errs):.2f} px; "
          f"a frame of false sources: {false_s:.2f} s, {'none' if none is None else 'WRONG'}")
    assert none is None
