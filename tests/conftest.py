"""Shared fixtures. Data from the paper live in ../shared/testdata and are never copied here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.time import Time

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
