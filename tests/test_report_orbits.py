"""The night report's tracks and orbits (issue 18): every track, the uncorrelated ones with
their own element sets, residual plots per fitted track; on the simulated small night run
through every stage, and again with its object's element set removed."""

from __future__ import annotations

import re
import shutil

import pandas as pd
import pytest
from orbits_realchain import track_figures

from pipelines.night import run_nights
from schemas import Archive


def _drop_element_set(archive: Archive, night: str, number: str) -> None:
    path = archive.path("tle", night=night)
    lines = path.read_text().splitlines()
    keep = [ln for i, ln in enumerate(lines)
            if not (ln[:7] in (f"1 {number}", f"2 {number}")
                    or (i + 1 < len(lines) and lines[i + 1].startswith(f"1 {number}")))]
    path.write_text("\n".join(keep) + "\n")


@pytest.fixture(scope="module")
def processed(small_night, tmp_path_factory):
    src, night = small_night
    archive = Archive(tmp_path_factory.mktemp("orbits-report") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    (report,) = run_nights(archive, [night])
    assert report.error is None
    return archive, night


@pytest.fixture(scope="module")
def uncatalogued(processed, tmp_path_factory):
    """The same night with its one object's element set taken out of tle.txt."""
    src, night = processed
    archive = Archive(tmp_path_factory.mktemp("orbits-report-uct") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    _drop_element_set(archive, night, "90001")
    (report,) = run_nights(archive, [night])
    assert report.error is None
    return archive, night


def _html(archive, night) -> str:
    return archive.path("report_html", night=night).read_text()


def test_the_report_lists_each_track_with_its_orbit_and_residual_plot(processed):
    archive, night = processed
    page = _html(archive, night)
    assert "<h2>Tracks and orbits</h2>" in page
    assert "1 tracks: 1 of catalog objects, <b>0 uncorrelated</b>" in page
    assert re.search(r"<td>T0001</td><td>90001</td><td>catalog</td>", page)
    assert "alt='residuals T0001'" in page and "None: every track is a catalog object" in page


def test_without_its_element_set_the_object_is_one_uncorrelated_track_with_its_own_set(
        uncatalogued):
    archive, night = uncatalogued
    tracks = pd.read_parquet(archive.path("tracks", night=night))
    orbits = pd.read_parquet(archive.path("orbits", night=night))
    assert tracks[["track_id", "object_id", "correlated"]].values.tolist() == [
        ["T0001", "90000", False]]
    assert orbits.status.tolist() == ["ok"] and orbits.tle_line1[0].startswith("1 90000U")
    page = _html(archive, night)
    assert "<b>1 uncorrelated</b>" in page and "UCT 90000" in page


def test_the_orbit_is_closer_to_the_truth_than_the_detections(processed):
    """Acceptance: 3-D rms of the orbit at the detection times at most half the detections'
    own, both against the truth element set (tests/orbits_realchain.py, the sweep's figures)."""
    (row,) = track_figures(*processed).itertuples()
    assert row.orbit_rms_km <= 0.5 * row.det_rms_km, row
    assert row.covered  # the 3-sigma covariance holds the epoch error


def test_the_catalog_element_set_is_never_used_by_the_fit(processed, uncatalogued):
    """With its element set removed the same detections give the same orbit, bit for bit."""
    cols = ["epoch", "x_km", "y_km", "z_km", "vx_km_s", "vy_km_s", "vz_km_s", "rms_weighted"]
    with_set, without = (pd.read_parquet(a.path("orbits", night=n))[cols]
                         for a, n in (processed, uncatalogued))
    pd.testing.assert_frame_equal(with_set, without)
