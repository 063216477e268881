"""Accuracy of the whole chain in the fast suite: a short night of rendered frames with one
MEO, one HEO and one GEO object among a crowded element-set file, run through every stage
(pair, catalog, calibrate, difference, rematch, predict, triangulate, report) and scored
against the simulator's truth: detection, range error, identification, false detections.

The element sets are the 232 real ones of the paper's night (../shared/testdata; the test
skips without them) and one synthetic GEO set written beside them: the real file's only
geosynchronous object (MOLNIYA 1-S, at 106.7 E) is 1-2 deg above Feleacu's horizon that night.
Predict and identification choose among all 233 sets. Full-size frames of the paper's
sensor, five pairs per object (about 30 s here). The sweeps over seeds and scenarios stay in
the slow set (test_triangulate_realchain.py, test_triangulate_sweep.py).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np
import pytest
from astropy.time import Time
from conftest import SHARED_TESTDATA
from triangulate_realchain import ACCEPT
from triangulate_standin import truth_comparison

from geometry import Station, geodetic_to_itrs_km, itrs_to_radec_deg, read_tles
from pipelines.simulate import PassSpec, get_scenario, simulate_night
from pipelines.simulate.elements import element_set_through, tle_text
from pipelines.simulate.scenario import FELEACU, PAPER_PASSES
from schemas import Archive, read_table

REAL_TLE = SHARED_TESTDATA / "tle_2012-10-22_gnss_molniya.txt"
NIGHT = "crowded"
WINDOW_S = 24.0  # with the scenario's 8 s margins: five 5 s frames at 8 s cadence per object
GEO_MID = "2012-10-22T22:05:00"
GEO_SATNUM = 90001

#: Range MAE bounds per class (km). MEO and HEO: issue 8's acceptance figures (measured on
#: this night, seeds 1-3: MEO 5.8-12.9, HEO 74-115). GEO has no acceptance figure: its
#: one-detection sigma is ~350 km at 38,000 km on a 37 km baseline; measured 103-189 km.
MAE_BOUND_KM = {"MEO": ACCEPT["meo_mae_km"], "HEO": ACCEPT["heo_mae_km"], "GEO": 400.0}
MIN_DETECTED = 0.8  # of each planned object's pairs (measured: every pair, seeds 1-3)


def _window(mid: str) -> tuple[str, str]:
    t = Time(mid, scale="utc")
    half = WINDOW_S / 2 * u.s
    return (t - half).utc.isot[:19], (t + half).utc.isot[:19]


def _geo_element_set() -> tuple[PassSpec, str]:
    """A GEO object 0.3 deg north of the equator on Feleacu's meridian (an exactly equatorial
    point makes the synthetic-element construction miss by ~1 km at some epochs), its pass and
    the element set's text."""
    tm = Time(GEO_MID, scale="utc")
    point = geodetic_to_itrs_km(0.3, FELEACU.lon_deg, 35786e3)
    tle = element_set_through(point, tm, "GEO", satnum=GEO_SATNUM, name="GEO TEST",
                              rng=np.random.default_rng(3))
    st = Station(FELEACU.id, FELEACU.lat_deg, FELEACU.lon_deg, FELEACU.height_m)
    d = point - st.itrs_km
    ra, dec = itrs_to_radec_deg(d / np.linalg.norm(d), tm, location=st.location)
    spec = PassSpec("GEOSOUTH", "GEO TEST", "GEO TEST", *_window(GEO_MID), float(ra),
                    float(dec), float(np.linalg.norm(d)), "GEO", 35.0)
    return spec, tle_text([tle])


def _planned_passes(geo: PassSpec) -> tuple[PassSpec, ...]:
    """GPS PRN 10 and Molniya 1-91 of the paper (Table 2) cut to WINDOW_S around their
    middles (Molniya without its flicker: this test is not about faint frames), and the GEO."""
    def cut(p: PassSpec, **changes) -> PassSpec:
        t0, t1 = Time(p.start_utc, scale="utc"), Time(p.end_utc, scale="utc")
        return dataclasses.replace(p, **dict(zip(("start_utc", "end_utc"),
                                                 _window((t0 + (t1 - t0) / 2).utc.isot),
                                                 strict=True)), **changes)

    gps = next(p for p in PAPER_PASSES if p.name == "GPS PRN 10")
    molniya = next(p for p in PAPER_PASSES if p.name == "Molniya 1-91")
    return (geo, cut(gps), cut(molniya, flicker=False))


@pytest.fixture(scope="module")
def crowded_night(tmp_path_factory):
    """(archive, {object id: class}) of the processed night; simulated once per module."""
    if not REAL_TLE.exists():
        pytest.skip(f"{REAL_TLE} absent: the paper's element sets live outside the repository "
                    "(CI has them)")
    from pipelines.night import run_nights

    root = tmp_path_factory.mktemp("crowded")
    geo, geo_text = _geo_element_set()
    tle_path = root / "tle_real_and_geo.txt"
    tle_path.write_text(REAL_TLE.read_text() + geo_text)
    passes = _planned_passes(geo)
    scenario = get_scenario("paper").with_(name="crowded", passes=passes, margin_s=8.0)
    archive = Archive(root / "archive")
    simulate_night(archive, scenario, seed=1, tle_path=tle_path, night=NIGHT, workers=2)
    report = run_nights(archive, [NIGHT])[0]
    assert report.error is None, report.error
    by_name = {t.name.strip(): str(t.satnum) for t in read_tles(tle_path, strict=False)}
    planned = {by_name[p.catalog_name]: p.orbit_class.split("-")[0] for p in passes}
    return archive, planned


def _scored(archive):
    """(truth rows seen in both frames, detections beside their truth objects)."""
    truth = read_table("truth_objects", archive.path("truth_objects", night=NIGHT)).to_pandas()
    return (truth[truth.visible_left & truth.visible_right], truth_comparison(archive, NIGHT))


def test_the_night_holds_three_orbit_classes_among_233_element_sets(crowded_night):
    archive, planned = crowded_night
    assert sorted(planned.values()) == ["GEO", "HEO", "MEO"]
    assert len(read_tles(archive.path("tle", night=NIGHT), strict=False)) == 233
    seen, _ = _scored(archive)
    for obj in planned:
        assert (seen.object_id == obj).sum() == 5, obj


def test_every_planned_object_is_detected_in_most_of_its_pairs(crowded_night):
    archive, planned = crowded_night
    seen, comp = _scored(archive)
    found = set(zip(comp.pair_id, comp.truth_id, strict=True))
    for obj, cls in planned.items():
        pairs = seen.pair_id[seen.object_id == obj]
        rate = np.mean([(p, obj) in found for p in pairs])
        assert rate >= MIN_DETECTED, f"{cls} {obj}: detected in {rate:.0%} of its pairs"


def test_range_errors_stay_within_each_class_bound(crowded_night):
    archive, planned = crowded_night
    _, comp = _scored(archive)
    for obj, cls in planned.items():
        err = comp.error_km[comp.truth_id == obj].abs()
        assert len(err) and err.mean() <= MAE_BOUND_KM[cls], (
            f"{cls} {obj}: range MAE {err.mean():.1f} km over {len(err)} detections")


def test_range_sigmas_cover_the_errors(crowded_night):
    _, comp = _scored(crowded_night[0])
    assert (comp.z.abs() <= 3).all(), comp[comp.z.abs() > 3]


def test_every_detection_is_identified_as_its_truth_object(crowded_night):
    _, comp = _scored(crowded_night[0])
    matched = comp[comp.truth_id.notna()]
    assert len(matched)
    assert (matched.object_id == matched.truth_id).all(), matched[["pair_id", "object_id",
                                                                   "truth_id"]]


def test_no_detection_is_false(crowded_night):
    _, comp = _scored(crowded_night[0])
    assert comp.truth_id.notna().all(), comp[comp.truth_id.isna()]
