"""Focal length refined from calibrated frames (issue 3, item 3, second mode).

Unit tests on synthetic star sets (exact pinhole projections), then the whole chain on a
simulated night whose frames and manifest carry a focal length 0.1 % off the truth:
catalog -> calibrate -> ``skyrange calibrate focal --night`` (read and print) must land within
0.01 % of the simulator's truth (truth/frames.parquet focal_px). The ``focal`` stage and
``--write-manifest`` are tests/test_focal_stage.py's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil

import numpy as np
import pandas as pd
import pytest
from astropy.time import Time

from algorithms.focal import (
    FrameStars,
    joint_focal_fit,
    paper_pair_focals,
    pinhole_pair_focals,
    refine_focal_from_frames,
)
from geometry import rotation_look_at
from pipelines.commands import focal as focal_commands
from pipelines.runner import run_stage
from schemas import Archive, read_raw_frame, read_table, write_manifest, write_raw_frame
from stages.catalog import CatalogStage
from stages.starmatch import CalibrateStage

F_TRUE = 79_800.0
W, H = 2352, 1568
XC, YC = (W - 1) / 2, (H - 1) / 2
OFF = 1.001  # the deliberate focal error of the simulated nights


def _frame(rng, k, f=F_TRUE, n=30, noise_px=0.05, mirrored=False, station="cam"):
    """A frame of ``n`` stars on a random pointing: true R, the stars' directions and their
    exact pinhole pixels plus Gaussian noise."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = rotation_look_at(axis, rng.normal(size=3))
    if mirrored:
        R = np.diag([-1.0, 1.0, 1.0]) @ R
    xy = np.column_stack([rng.uniform(20, W - 20, n), rng.uniform(20, H - 20, n)])
    rays = np.column_stack([(xy[:, 0] - XC) / f, (xy[:, 1] - YC) / f, np.ones(n)])
    u = rays @ R  # R^T rays: camera -> ITRS (R is orthogonal)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return FrameStars(frame_id=f"{station}-{k:03d}", station=station, t_mid=Time("J2012.8"),
                      R=R, focal_px=f, xc_px=XC, yc_px=YC, star_id=np.arange(n), u=u,
                      xy=xy + rng.normal(scale=noise_px, size=xy.shape))


def _perturbed(fr: FrameStars, rng, angle_rad=2e-5, focal_px=None) -> FrameStars:
    """The same frame with its R off by a small rotation and another starting f."""
    w = rng.normal(size=3)
    w *= angle_rad / np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return dataclasses.replace(fr, R=(np.eye(3) + K) @ fr.R,
                               focal_px=fr.focal_px if focal_px is None else focal_px)


# --- star pairs -----------------------------------------------------------------------------

def test_pinhole_pairs_are_exact_and_eq1_is_biased_off_axis():
    rng = np.random.default_rng(1)
    fr = _frame(rng, 0, noise_px=0.0)
    exact = pinhole_pair_focals(fr.u, fr.xy, XC, YC)
    np.testing.assert_allclose(exact, F_TRUE, rtol=1e-9)
    paper = paper_pair_focals(fr.u, fr.xy)
    bias = np.median(paper) / F_TRUE - 1
    assert 1e-6 < abs(bias) < 2e-4  # squares of field angles, ~1e-4 on a 2-degree field


def test_eq1_is_exact_for_a_pair_with_one_star_on_the_axis():
    f = 79_772.22
    xy = np.array([[XC, YC], [XC + 900.0, YC - 400.0]])
    rays = np.column_stack([(xy[:, 0] - XC) / f, (xy[:, 1] - YC) / f, np.ones(2)])
    u = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    assert paper_pair_focals(u, xy)[0] == pytest.approx(f, rel=1e-11)
    assert pinhole_pair_focals(u, xy, XC, YC)[0] == pytest.approx(f, rel=1e-11)


# --- joint least squares --------------------------------------------------------------------

def test_joint_fit_recovers_f_from_a_wrong_start_with_an_honest_sigma():
    rng = np.random.default_rng(2)
    errors, sigmas = [], []
    for _ in range(6):
        frames = [_perturbed(_frame(rng, k), rng, focal_px=F_TRUE * OFF) for k in range(8)]
        fit = joint_focal_fit(frames)
        errors.append(fit.focal_px - F_TRUE)
        sigmas.append(fit.sigma_px)
        assert fit.frames == 8 and fit.stars == 240 and fit.rejected == 0
        assert fit.rms_px == pytest.approx(0.05 * np.sqrt(2), rel=0.2)
        assert fit.frame_focal_px.shape == (8,)
    z = np.array(errors) / np.array(sigmas)
    assert np.max(np.abs(z)) < 4 and np.sqrt(np.mean(z**2)) < 2.0
    assert np.max(np.abs(errors)) < 1e-5 * F_TRUE


def test_joint_fit_handles_a_mirrored_camera_and_rejects_a_false_match():
    rng = np.random.default_rng(3)
    frames = [_frame(rng, k, mirrored=True) for k in range(4)]
    bad = frames[1].xy.copy()
    bad[5] += (6.0, -4.0)  # a wrongly matched star
    frames[1] = dataclasses.replace(frames[1], xy=bad)
    fit = joint_focal_fit([_perturbed(fr, rng, focal_px=F_TRUE / OFF) for fr in frames])
    assert fit.rejected == 1
    assert abs(fit.focal_px - F_TRUE) < 4 * fit.sigma_px
    assert all(np.linalg.det(R) < 0 for R in fit.rotations)


def test_refine_gives_one_result_per_station():
    rng = np.random.default_rng(4)
    frames = ([_frame(rng, k, station="left") for k in range(3)]
              + [_frame(rng, k, f=F_TRUE + 60, station="right") for k in range(3)])
    res = refine_focal_from_frames(frames)
    assert list(res) == ["left", "right"]
    assert res["right"].joint.focal_px == pytest.approx(F_TRUE + 60, rel=1e-5)
    assert res["left"].pairs.pairs == res["left"].pinhole.pairs == 3 * 435
    assert res["left"].summary()["pairs"]["frames"] == 3


def test_joint_fit_refuses_too_few_stars():
    rng = np.random.default_rng(5)
    with pytest.raises(ValueError, match="too few stars"):
        joint_focal_fit([_frame(rng, 0, n=1)])
    with pytest.raises(ValueError, match="no frames"):
        joint_focal_fit([])


# --- the whole chain on a simulated night ---------------------------------------------------

def off_focal_night(src: Archive, night: str, dest, scale: float = OFF) -> Archive:
    """A copy of a simulated night whose frames (FOCALPX) and manifest (camera focal_px) give
    ``scale`` times the true focal length, with the catalog and calibrate stages run.

    The calibrate stage starts from each frame's FOCALPX and keeps it (fit_focal=False), so
    the headers are what puts the error into the calibrations; the manifest is edited too so
    that both say the same."""
    archive = Archive(dest)
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    for path in sorted(archive.night_dir(night).glob("raw/*/*.fits")):
        image, header = read_raw_frame(path)
        write_raw_frame(path, image, dataclasses.replace(header, focal_px=header.focal_px
                                                          * scale))
    m = archive.manifest(night)
    write_manifest(archive.path("night_manifest", night=night), dataclasses.replace(
        m, stations=tuple(dataclasses.replace(s, camera=dataclasses.replace(
            s.camera, focal_px=s.camera.focal_px * scale)) for s in m.stations)))
    run_stage(CatalogStage(), archive, night)
    run_stage(CalibrateStage(), archive, night)
    return archive


def run_cli(archive: Archive, *argv: str) -> int:
    parser = argparse.ArgumentParser(prog="skyrange")
    parser.add_argument("--archive")
    focal_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["--archive", str(archive.root), *argv])
    return args.func(args)


def truth_focal(archive: Archive, night: str) -> pd.Series:
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    return truth.groupby("station").focal_px.median()


@pytest.fixture(scope="module")
def off_night(small_night, tmp_path_factory):
    src, night = small_night
    return off_focal_night(src, night, tmp_path_factory.mktemp("focal-off") / "archive"), night


def check_night_report(out: dict, truth: pd.Series, tol: float = 1e-4) -> None:
    """Print the figures and check every estimate against the truth."""
    for st, e in out["stations"].items():
        t = truth[st]
        j, p, q = e["joint"], e["pairs"], e["pinhole_pairs"]
        print(f"\n{st}: truth {t:,.2f}  manifest {e['manifest_px']:,.2f} "
              f"({(e['manifest_px'] / t - 1) * 100:+.4f} %), {e['frames']} frames")
        print(f"  eq.1 pairs ({p['pairs']}): median {p['median_px']:,.2f} "
              f"({(p['median_px'] / t - 1) * 100:+.4f} %), mean {p['mean_px']:,.2f}, "
              f"std {p['std_px']:.2f}, clipped {p['robust_px']:,.2f}")
        print(f"  pinhole pairs: median {q['median_px']:,.2f} "
              f"({(q['median_px'] / t - 1) * 100:+.4f} %)")
        print(f"  joint LSQ: {j['focal_px']:,.2f} +/- {j['sigma_px']:.2f} px "
              f"({(j['focal_px'] / t - 1) * 100:+.5f} %), frame scatter "
              f"{j['frame_scatter_px']:.2f} px, rms {j['rms_px']:.3f} px")
        assert e["manifest_px"] == pytest.approx(t * OFF, rel=1e-9)
        assert e["calibrations_px"] == pytest.approx(t * OFF, rel=1e-9)
        assert e["truth_px"] == t
        assert abs(j["focal_px"] / t - 1) < tol
        assert abs(j["focal_px"] - t) < 5 * j["sigma_px"] + 1e-6 * t
        assert abs(q["median_px"] / t - 1) < tol
        assert abs(p["median_px"] / t - 1) < tol
        assert j["frames"] == e["frames"] >= 8 and j["rejected"] <= 0.05 * j["stars"]


def night_files(archive: Archive, night: str) -> dict[str, int]:
    return {p.relative_to(archive.root).as_posix(): p.stat().st_mtime_ns
            for p in archive.night_dir(night).rglob("*") if p.is_file()}


def test_night_mode_lands_within_a_hundredth_of_a_percent_of_the_truth(off_night, capsys):
    archive, night = off_night
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["night"] == night
    with capsys.disabled():
        check_night_report(out, truth_focal(archive, night))


def test_night_mode_only_reads_and_prints(off_night, capsys):
    archive, night = off_night
    before = night_files(archive, night)
    assert run_cli(archive, "calibrate", "focal", "--night", night) == 0
    text = capsys.readouterr().out
    assert "joint least squares" in text and "--stage focal" in text
    assert night_files(archive, night) == before


def test_night_mode_plot_writes_one_png_per_station_where_asked(off_night, tmp_path, capsys):
    archive, night = off_night
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--json", "--plot",
                   f"{tmp_path}/") == 0
    out = json.loads(capsys.readouterr().out)
    for st, e in out["stations"].items():
        png = tmp_path / f"focal_{st}.png"
        assert e["plot"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_night_mode_bad_input_names_the_problem(off_night, tmp_path, capsys, testdata):
    archive, night = off_night
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--station", "nope") == 2
    assert "no station 'nope'" in capsys.readouterr().err
    assert run_cli(archive, "calibrate", "focal") == 2
    assert "STARS.csv or --night" in capsys.readouterr().err
    table = str(testdata / "paper_table1_reference_stars.csv")
    assert run_cli(archive, "calibrate", "focal", table, "--write-manifest") == 2
    assert "need --night" in capsys.readouterr().err
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--write-manifest",
                   "--plot", str(tmp_path / "x.png")) == 2
    assert "--plot is for the read-only mode" in capsys.readouterr().err
    empty = Archive(tmp_path / "empty")
    shutil.copytree(archive.night_dir(night), empty.night_dir(night),
                    ignore=shutil.ignore_patterns("calibrate"))
    assert run_cli(empty, "calibrate", "focal", "--night", night) == 2
    assert "run the calibrate stage first" in capsys.readouterr().err


@pytest.mark.slow
def test_full_size_paper_night_lands_within_a_hundredth_of_a_percent(tmp_path, capsys):
    from pipelines.simulate import get_scenario, simulate_night

    src = Archive(tmp_path / "sim")
    res = simulate_night(src, get_scenario("paper").with_(max_pairs=8), seed=2, workers=2)
    archive = off_focal_night(src, res.night, tmp_path / "archive")
    assert run_cli(archive, "calibrate", "focal", "--night", res.night, "--json") == 0
    out = json.loads(capsys.readouterr().out)
    with capsys.disabled():
        check_night_report(out, truth_focal(archive, res.night))
