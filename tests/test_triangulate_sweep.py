"""Issue 8 acceptance sweeps on whole stand-in nights (slow; ``make test-all``).

TEST STAND-IN inputs (tests/triangulate_standin.py): calibrations from the true rotations (or
rotated by a known error), candidates from the true streaks with noise, lost ends and false
blobs. The paper scenario with the real element sets and with synthetic ones, and at least ten
other seeds and scenarios: other pointings and rolls, a mirror-reversed right camera, a clock
offset between the stations, calibration errors, noisier blobs, co-located GEO satellites.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SHARED_TESTDATA
from triangulate_standin import evaluate, run_products, short_paper_scenario, standin_night

from pipelines.simulate import get_scenario
from pipelines.simulate.scenario import FELEACU, MARISEL, PassSpec

TLE = SHARED_TESTDATA / "tle_2012-10-22_gnss_molniya.txt"


def geo_cluster_scenario():
    """Three GEO satellites a few tens of px apart, due south of Feleacu."""
    from astropy.time import Time

    from geometry import Station, geodetic_to_itrs_km, itrs_to_radec_deg

    t = Time("2012-10-22T22:00:00", scale="utc")
    st = Station("feleacu", FELEACU.lat_deg, FELEACU.lon_deg, FELEACU.height_m)
    passes = []
    for k, (dlon, dlat) in enumerate(((0.0, 0.0), (0.012, 0.0), (-0.008, 0.0))):
        X = geodetic_to_itrs_km(dlat, FELEACU.lon_deg + dlon, 35786e3)
        d = (X - st.itrs_km) / np.linalg.norm(X - st.itrs_km)
        ra, dec = itrs_to_radec_deg(d, t, location=st.location)
        passes.append(PassSpec("GEO1", f"GEO {k + 1}", f"GEO {k + 1}", "2012-10-22T21:59:20",
                               "2012-10-22T22:00:40", float(ra), float(dec),
                               float(np.linalg.norm(X - st.itrs_km)), "GEO", 40.0))
    return get_scenario("paper").with_(name="geo-cluster", passes=tuple(passes))


def _cases():
    paper = get_scenario("paper")
    real = TLE if TLE.exists() else None
    mirrored = paper.with_(stations=(FELEACU, dataclasses.replace(MARISEL, mirrored=True)))
    offset = paper.with_(stations=(FELEACU, dataclasses.replace(MARISEL, clock_offset_s=0.2)))
    short = short_paper_scenario(60.0)
    return [
        # name, scenario, seed, tle, kwargs
        ("paper real TLEs", paper, 1, real, {}),
        ("paper synthetic", paper, 1, None, {}),
        ("paper real seed 2", paper, 2, real, {}),
        ("paper synthetic seed 3", paper, 3, None, {}),
        ("small seed 1", get_scenario("small"), 1, None, {}),
        ("small seed 7", get_scenario("small"), 7, None, {}),
        # 0.2 px of pointing error per camera is 3x what the calibrate stage leaves (its star
        # residuals are ~0.07 px rms): ranges degrade, the check is that sigma says so
        pytest.param(
            ("short real, calibration error 0.2 px", short, 4, real, {"cal_error_px": 0.2}),
            marks=pytest.mark.xfail(reason=(
                "32/36 MEO within 2 sigma (rms z 1.13): with the blobs' own uncertainty "
                "(triangulate v6+) sigma is the calibration's 0.2 px almost alone, and this "
                "night's errors carry a +21 km mean over 36 detections (2.7 standard errors) "
                "not yet explained; a rigid 0.2 px shift of each image alone gives rms z 0.88 "
                "(test_sigma_is_honest_under_calibration_error)"), strict=True)),
        ("short synthetic, noisy blobs x2", short, 5, None, {"noise_px": 1.0}),
        ("short synthetic, 10 false blobs a side", short, 6, None, {"n_false": 10}),
        ("mirrored right camera", mirrored.with_(passes=short.passes, margin_s=8.0), 8, None,
         {}),
        ("right clock +0.2 s", offset.with_(passes=short.passes, margin_s=8.0), 9, None, {}),
        ("co-located GEO", geo_cluster_scenario(), 10, None, {}),
    ]


def run_case(tmp_path, name, scenario, seed, tle, kwargs):
    night = "n" + str(abs(hash(name)) % 10**8)
    archive = standin_night(tmp_path / night, scenario, seed=seed, night=night, tle_path=tle,
                            **kwargs)
    run_products(archive, night)
    return evaluate(archive, night)


def _line(name, ev):
    parts = [f"{name:40s} false {ev['false']:2d} unid {ev['unidentified']:2d}"]
    for cls in ("MEO", "HEO", "GEO"):
        c = ev[cls]
        if c["visible"] or c["n"]:
            parts.append(f"{cls} {c['found']:3d}/{c['visible']:3d} mae {c['mae_km']:6.1f} "
                         f"me {c['mean_err_km']:6.1f} 2sig {c['within_2sigma']:.2f}")
    return " | ".join(parts)


@pytest.mark.slow
@pytest.mark.parametrize("case", _cases(), ids=lambda c: c[0])
def test_acceptance_sweep(case, tmp_path):
    name, scenario, seed, tle, kwargs = case
    ev = run_case(tmp_path, name, scenario, seed, tle, kwargs)
    print("\n" + _line(name, ev))
    assert ev["false"] == 0 and ev["unidentified"] == 0 and ev["misidentified"] == 0
    # the MAE limits are for the paper's sensor (2.5"/px); the same pixel errors on coarser
    # pixels (the 2x2-binned `small` scenario) give proportionally larger range errors
    scale = 79800.0 / min(s.focal_px * scenario.focal_scale for s in scenario.stations)
    check_mae = "cal_error_px" not in kwargs
    if ev["MEO"]["visible"]:
        assert ev["MEO"]["rate"] >= 0.95
        assert not check_mae or ev["MEO"]["mae_km"] <= 25 * scale
    if ev["HEO"]["visible"]:
        assert ev["HEO"]["rate"] >= 0.85
        assert not check_mae or ev["HEO"]["mae_km"] <= 150 * scale
    if ev["GEO"]["visible"]:
        assert ev["GEO"]["rate"] >= 0.95
    for cls in ("MEO", "HEO", "GEO"):
        if ev[cls]["n"] >= 10:
            assert ev[cls]["within_2sigma"] >= 0.9


@pytest.mark.slow
def test_real_chain_on_rendered_frames(tmp_path):
    """Rendered frames -> pair -> catalog -> calibrate (issue 4) -> difference (issue 5) ->
    predict -> triangulate -> report, on the short paper night with the real element sets;
    and the same night with the true rotations instead of the calibration (what calibration
    costs). Rates are reported overall and given a candidate on both sides (this stage's part).
    """
    import shutil

    from triangulate_standin import write_standin_calibrations

    from pipelines.runner import run_stage
    from pipelines.simulate import simulate_night
    from schemas import Archive
    from stages.base import STAGES

    archive = Archive(tmp_path / "a")
    night = "ps"
    simulate_night(archive, short_paper_scenario(40.0), seed=5, night=night,
                   tle_path=TLE if TLE.exists() else None, workers=2)
    for name in ("pair", "catalog", "calibrate", "difference", "predict", "triangulate",
                 "report"):
        run_stage(STAGES[name](), archive, night)
    ev = evaluate(archive, night)
    truth_r = Archive(tmp_path / "b")
    shutil.copytree(archive.night_dir(night), truth_r.night_dir(night))
    for name in ("difference", "predict", "triangulate", "report"):
        shutil.rmtree(truth_r.stage_dir(night, name))
    write_standin_calibrations(truth_r, night)  # over the calibrate stage's (star matches stay)
    for name in ("difference", "predict", "triangulate", "report"):
        run_stage(STAGES[name](), truth_r, night)
    ev_true = evaluate(truth_r, night)
    for label, e in (("real calibration", ev), ("true rotations", ev_true)):
        print("\n" + _line(label, e))
        for cls in ("MEO", "HEO"):
            c = e[cls]
            print(f"  {cls}: {c['found_with_candidates']}/{c['with_candidates']} detected where "
                  "differencing gave a candidate on both sides")
    for e in (ev, ev_true):
        assert e["false"] == 0 and e["unidentified"] == 0 and e["misidentified"] == 0
        for cls in ("MEO", "HEO"):
            c = e[cls]
            assert c["found_with_candidates"] >= 0.95 * c["with_candidates"]
            assert np.isnan(c["within_2sigma"]) or c["within_2sigma"] >= 0.9
        assert e["MEO"]["mae_km"] <= 25
        assert np.isnan(e["HEO"]["mae_km"]) or e["HEO"]["mae_km"] <= 150
