"""Shared fixtures. Data from the paper live in ../shared/testdata and are never copied here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.time import Time
from hypothesis import settings

# The same examples on every run and machine (reproducible like the rest of the suite): a
# property test that fails, fails again; `pytest --hypothesis-seed=random` explores further.
settings.register_profile("skyrange", derandomize=True)
settings.load_profile("skyrange")

REPO = Path(__file__).resolve().parents[1]
SHARED_TESTDATA = REPO.parent / "shared" / "testdata"


@pytest.fixture
def testdata() -> Path:
    """../shared/testdata, or skip: the paper's numbers are not in the repository."""
    if not SHARED_TESTDATA.is_dir():
        pytest.skip(f"{SHARED_TESTDATA} absent: the paper's test data live outside the repository "
                    "(CI has them)")
    return SHARED_TESTDATA


@pytest.fixture
def frame_header():
    """A valid raw-frame header (the Feleacu station of the paper)."""
    from schemas import FrameHeader

    return FrameHeader(
        station="feleacu", frame_id="f0001", date_obs=Time("2012-10-22T22:21:32.000",
                                                            scale="utc"),
        exptime_s=5.0, lat_deg=46.7101389, lon_deg=23.5935389, height_m=743.0,
        ra_deg=16.91, dec_deg=30.5, focal_px=79772.22, time_source="SIM", time_unc_s=0.001,
        instrume="Canon EOS 50D", telescop="Celestron C6-NGT", region="SAO54449")


@pytest.fixture
def small_image() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.poisson(5.0, size=(48, 64)).astype(np.uint8)


@pytest.fixture
def manifest():
    from schemas import CameraSpec, NightManifest, RegionSpec, ScheduleEntry, StationSpec

    cam = CameraSpec(instrume="Canon EOS 50D", telescop="C6-NGT", width_px=64, height_px=48)
    return NightManifest(
        night="2012-10-22",
        stations=(StationSpec("feleacu", 46.7101389, 23.5935389, 743.0, "left", cam),
                  StationSpec("marisel", 46.6762117, 23.1191400, 1130.0, "right", cam)),
        regions=(RegionSpec("SAO54449", 16.9, 30.5),),
        schedule=(ScheduleEntry("SAO54449", "2012-10-22T22:21:00", "2012-10-22T22:24:00"),),
        tle_file="tle.txt")


@pytest.fixture
def archive(tmp_path, manifest):
    """An archive with one night: its manifest and a TLE file."""
    from schemas import Archive, write_manifest

    arch = Archive(tmp_path / "archive")
    write_manifest(arch.path("night_manifest", night=manifest.night), manifest)
    arch.path("tle", night=manifest.night).write_text("TOY 1\nline a\nline b\n")
    return arch


# --- geometry core fixtures -------------------------------------------------------------------


@pytest.fixture
def paper_feleacu():
    """Left station of the paper (Sec. 7 text): N 46 42'36.50", E 23 35'36.74", 743 m."""
    from geometry import Station, dms_to_deg

    return Station("feleacu", dms_to_deg(46, 42, 36.50), dms_to_deg(23, 35, 36.74), 743.0)


@pytest.fixture
def paper_marisel():
    """Right station of the paper (Sec. 7 text): N 46 40'34.362", E 23 7'8.904", 1130 m."""
    from geometry import Station, dms_to_deg

    return Station("marisel", dms_to_deg(46, 40, 34.362), dms_to_deg(23, 7, 8.904), 1130.0)


@pytest.fixture
def paper_stereo_rig(paper_feleacu, paper_marisel):
    """Synthetic stereo rig on the paper's stations, both cameras on a target 20,000 km away.

    Returns a dict: cam_l, cam_r (paper focal lengths, 2352 x 1568 px), o_l, o_r (km),
    target (km, ITRS; 20,000 km from Feleacu at elevation ~60 deg toward the south-east).
    """
    import numpy as np

    from geometry import Camera, rotation_look_at

    o_l = paper_feleacu.itrs_km
    o_r = paper_marisel.itrs_km
    east, north, up = paper_feleacu.enu_basis
    el, az = np.radians(60.0), np.radians(150.0)
    direction = np.cos(el) * (np.sin(az) * east + np.cos(az) * north) + np.sin(el) * up
    target = o_l + 20000.0 * direction
    # the right camera looks ~200 px beside the target and is rolled, so nothing is symmetric
    off = target + 50.0 * east
    cam_l = Camera(rotation_look_at(target - o_l, [0, 0, 1.0]), 79772.22, 2352, 1568)
    cam_r = Camera(rotation_look_at(off - o_r, [0, 0, 1.0], np.radians(7.0)), 79839.60,
                   2352, 1568)
    return {"cam_l": cam_l, "cam_r": cam_r, "o_l": o_l, "o_r": o_r, "target": target}


@pytest.fixture(scope="session")
def small_night(tmp_path_factory):
    """A simulated ``small`` night (seed 1), shared by the tests that only read it.

    Returns (archive, night). Do not modify it; copy it first.
    """
    from pipelines.simulate import get_scenario, simulate_night
    from schemas import Archive

    archive = Archive(tmp_path_factory.mktemp("small-night") / "archive")
    result = simulate_night(archive, get_scenario("small"), seed=1, workers=2)
    return archive, result.night


@pytest.fixture
def small_night_copy(small_night, tmp_path):
    """A private copy of the simulated small night, to change: (archive, night)."""
    import shutil

    from schemas import Archive

    src, name = small_night
    archive = Archive(tmp_path / "archive-copy")
    shutil.copytree(src.night_dir(name), archive.night_dir(name))
    return archive, name


# --- triangulation, predictions, report (issue 8) ---------------------------------------------


@pytest.fixture(scope="session")
def standin_short_paper(tmp_path_factory):
    """TEST STAND-IN night (tests/triangulate_standin.py): the paper's six passes cut to 40 s,
    truth only (no frames rendered), with the real element sets when ../shared has them;
    ``calibrations`` from the true rotations, ``candidates`` from the true streaks with noise
    and false blobs; one left frame's calibration marked failed. Predict, triangulate and
    report have run. Returns (archive, night). Do not modify it."""
    from triangulate_standin import run_products, short_paper_scenario, standin_night

    tle = SHARED_TESTDATA / "tle_2012-10-22_gnss_molniya.txt"
    archive = standin_night(tmp_path_factory.mktemp("standin") / "archive",
                            short_paper_scenario(), seed=5, night="paper-short",
                            tle_path=tle if tle.exists() else None,
                            fail_frames=("feleacu-00003",))
    run_products(archive, "paper-short")
    return archive, "paper-short"


@pytest.fixture
def no_hash_memo(monkeypatch):
    """A fresh ``skyrange`` process's view: nothing hashed in memory; every sha256_file call
    counted (the names of the files read to hash them)."""
    from pipelines import provenance as prov

    monkeypatch.setattr(prov, "_HASHES", {})
    monkeypatch.setattr(prov, "_STATES", {})
    calls = []
    real = prov.sha256_file
    monkeypatch.setattr(prov, "sha256_file", lambda p: calls.append(Path(p).name) or real(p))
    return calls

