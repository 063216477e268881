"""A two-station rehearsal on the simulated rig gives a night the pipeline takes
(pipelines.capture.rehearsal, ``skyrange rehearse``, ``skyrange capture``)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.capture.rehearsal import prepare_night, rehearse_station
from pipelines.cli import main
from pipelines.simulate import get_scenario
from schemas import Archive, read_raw_frame, read_table

TINY = dict(width_px=294, height_px=196, focal_scale=0.125)


@pytest.fixture(scope="module")
def rehearsed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rehearsal")
    archive = Archive(tmp / "archive")
    scenario = get_scenario("small").with_(**TINY)
    manifest = prepare_night(archive, "rehearsal", scenario, seed=3)
    runs = {st.id: rehearse_station(archive, "rehearsal", st.id, tmp / "tether" / st.id,
                                    seed=3 + i)
            for i, st in enumerate(manifest.stations)}
    return archive, manifest, runs


def test_both_stations_capture_every_slot_with_gps_pps_time(rehearsed):
    archive, manifest, runs = rehearsed
    for st in manifest.stations:
        refs = archive.find("raw_frame", night="rehearsal", station=st.id)
        assert len(refs) == runs[st.id].summary.captured == 10
        img, h = read_raw_frame(refs[0].path)
        assert img.shape == (196, 294) and h.time_source == "GPS-PPS"
        assert img.max() > 100  # stars were rendered into the frame
        log = read_table("capture_log", archive.path("capture_log", night="rehearsal",
                                                     station=st.id))
        assert log.num_rows > 10


def test_the_stations_shutters_open_together_despite_different_lags(rehearsed):
    archive, manifest, runs = rehearsed
    lags = [st.camera.shutter_lag_s for st in manifest.stations]
    assert lags[0] != lags[1]
    opens = [np.array([e["open_utc"] for e in runs[st.id].rig.camera.exposures])
             for st in manifest.stations]
    assert np.max(np.abs(opens[0] - opens[1])) < 0.001


def test_the_pair_stage_pairs_every_rehearsed_frame(rehearsed):
    from pipelines.runner import run_stage
    from stages.pair import PairStage

    archive, manifest, runs = rehearsed
    run_stage(PairStage(), archive, "rehearsal", force=True)
    pairs = read_table("pairs", archive.path("pairs", night="rehearsal")).to_pandas()
    assert (pairs.status == "paired").sum() == 10 and len(pairs) == 10
    assert pairs.dt_s.abs().max() < 0.001


def test_capture_command_on_the_simulated_rig(tmp_path, capsys):
    archive = Archive(tmp_path / "archive")
    prepare_night(archive, "cli-night", get_scenario("small").with_(**TINY))
    code = main(["--archive", str(archive.root), "capture", "cli-night", "--station", "feleacu",
                 "--simulated-rig", "--no-render", "--tether", str(tmp_path / "t"),
                 "--faults", "missing@2,gps_loss@30+20"])
    out = capsys.readouterr().out
    assert code == 0 and "feleacu: 9 captured, 1 missed" in out
    log = read_table("capture_log", archive.path("capture_log", night="cli-night",
                                                 station="feleacu")).to_pandas()
    assert {"missed", "gps_lost", "gps_fix"} <= set(log.event)


def test_capture_without_a_config_is_an_error_in_plain_words(tmp_path, capsys):
    code = main(["--archive", str(tmp_path), "capture", "n", "--station", "s"])
    assert code == 2 and "--config" in capsys.readouterr().err
