"""CCSDS TDM 2.0 and OEM 2.0 (KVN) read back by an independent parser (ccsds_ndm, a test-only
dependency), and three-line TLE files by sgp4: the same numbers come back (times to 1 ms,
angles to 0.01", ranges and positions to 1 m)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sgp4.api import Satrec

from algorithms.exports import oem_kvn, tdm_kvn, tle_text
from algorithms.exports.tdm import RANGE_COMMENT

ndm_io = pytest.importorskip("ccsds_ndm.ndm_io")

CREATED = pd.Timestamp("2024-05-01T12:00:00", tz="UTC")
# The element set of the format's textbook example (CelesTrak / Wikipedia "Two-line element
# set"): the ISS on 2008-09-20
ISS = ("1 25544U 98067A   08264.51782528 -.00002182  00000-0 -11606-4 0  2927",
       "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.72125391563537")


def _parse(text: str, tmp_path, name: str):
    path = tmp_path / name
    path.write_text(text)
    return ndm_io.NdmIo().from_path(path)


def _epoch(s: str) -> pd.Timestamp:
    return pd.Timestamp(s, tz="UTC")


def _track(n=12, seed=5):
    rng = np.random.default_rng(seed)
    t = _epoch("2012-10-22T22:21:02.5") + pd.to_timedelta(8 * np.arange(n)
                                                          + rng.uniform(0, 1e-3, n), unit="s")
    return pd.DataFrame({"t_obs": t, "ra_deg": rng.uniform(0, 360, n),
                         "dec_deg": rng.uniform(-90, 90, n),
                         "range_km": rng.uniform(19000, 26000, n)})


def test_tdm_parses_back_to_the_same_times_angles_and_ranges(tmp_path):
    obs = _track()
    text = tdm_kvn(obs, track_id="T0001", station="feleacu", object_id="90001", exptime_s=5.0,
                   creation_utc=CREATED)
    tdm = _parse(text, tmp_path, "t.tdm")
    assert tdm.version == "2.0"
    (seg,) = tdm.body.segment
    rows = {}
    for o in seg.data.observation:
        r = rows.setdefault(o.epoch, {})
        for key in ("angle_1", "angle_2", "range"):
            value = getattr(o, key)
            if value is not None:
                r[key] = value.value if hasattr(value, "value") else value
    assert len(rows) == len(obs)
    for (epoch, r), want in zip(sorted(rows.items()), obs.itertuples(), strict=True):
        assert abs((_epoch(epoch) - want.t_obs).total_seconds()) < 1e-3
        assert abs(r["angle_1"] - want.ra_deg) * 3600 < 0.01
        assert abs(r["angle_2"] - want.dec_deg) * 3600 < 0.01
        assert abs(r["range"] - want.range_km) * 1000 < 1.0


def test_tdm_metadata_say_what_the_issue_asks(tmp_path):
    text = tdm_kvn(_track(), track_id="T0007", station="marisel", object_id="25544",
                   exptime_s=5.0, creation_utc=CREATED)
    meta = _parse(text, tmp_path, "t.tdm").body.segment[0].metadata
    assert meta.track_id == "T0007" and meta.time_system == "UTC"
    assert (meta.participant_1, meta.participant_2) == ("marisel", "25544")
    assert meta.angle_type.value == "RADEC" and meta.reference_frame.value == "EME2000"
    assert meta.range_units.value == "km"
    assert meta.integration_interval == 5.0 and meta.integration_ref.value == "MIDDLE"
    assert meta.path == "2,1" and meta.timetag_ref.value == "RECEIVE"
    assert any("triangulated" in c and "not a signal range" in c for c in meta.comment)
    assert RANGE_COMMENT.split()[0] == "RANGE"


def test_tdm_without_ranges_or_exposure_leaves_their_keywords_out(tmp_path):
    obs = _track().assign(range_km=np.nan)
    text = tdm_kvn(obs, track_id="T0001", station="feleacu", object_id="90001",
                   exptime_s=None, creation_utc=CREATED)
    assert "\nRANGE" not in text and "INTEGRATION" not in text
    meta = _parse(text, tmp_path, "t.tdm").body.segment[0].metadata
    assert meta.range_units is None and meta.integration_interval is None


def test_every_tdm_keyword_written_is_one_the_parser_knows(tmp_path):
    text = tdm_kvn(_track(), track_id="T0001", station="feleacu", object_id="90001",
                   exptime_s=5.0, creation_utc=CREATED)
    meta = _parse(text, tmp_path, "t.tdm").body.segment[0].metadata
    block = text.split("META_START\n")[1].split("META_STOP")[0].splitlines()
    keys = [ln.split(" = ")[0].lower() for ln in block if not ln.startswith("COMMENT")]
    assert all(getattr(meta, k) is not None for k in keys), keys  # none silently dropped


def _covariance(seed=2):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(6, 6)) * np.r_[[0.5] * 3, [5e-4] * 3]
    return a @ a.T


def test_oem_parses_back_to_the_same_states_and_covariance(tmp_path):
    sat = Satrec.twoline2rv(*ISS)
    epochs = [_epoch("2008-09-20T12:25:40") + pd.Timedelta(seconds=60 * k) for k in range(5)]
    states = []
    for t in epochs:
        jd = t.to_julian_date()
        _, r, v = sat.sgp4(np.floor(jd - 0.5) + 0.5, jd - (np.floor(jd - 0.5) + 0.5))
        states.append([*r, *v])
    states, cov = np.array(states), _covariance()
    text = oem_kvn(epochs, states, cov, object_name="UCT 90001", object_id="90001",
                   creation_utc=CREATED)
    oem = _parse(text, tmp_path, "o.oem")
    (seg,) = oem.body.segment
    meta = seg.metadata
    assert (meta.center_name, meta.ref_frame, meta.time_system) == ("EARTH", "EME2000", "UTC")
    assert (meta.object_name, meta.object_id) == ("UCT 90001", "90001")
    back = seg.data.state_vector
    assert len(back) == len(states)
    for sv, t, s in zip(back, epochs, states, strict=True):
        assert abs((_epoch(sv.epoch) - t).total_seconds()) < 1e-3
        got = [getattr(sv, k).value for k in ("x", "y", "z", "x_dot", "y_dot", "z_dot")]
        assert np.abs(np.array(got[:3]) - s[:3]).max() * 1000 < 1.0
        assert np.abs(np.array(got[3:]) - s[3:]).max() * 1e6 < 1.0  # mm/s
    (c,) = seg.data.covariance_matrix
    names = ["x", "y", "z", "x_dot", "y_dot", "z_dot"]
    for i in range(6):
        for j in range(i + 1):
            got = getattr(c, f"c{names[i]}_{names[j]}").value
            assert got == pytest.approx(cov[i, j], rel=1e-9, abs=1e-300)
    assert c.cov_ref_frame == "EME2000" and _epoch(c.epoch) == epochs[0]


def test_an_oem_covariance_that_is_not_symmetric_is_refused():
    cov = _covariance()
    cov[0, 1] += 1.0
    with pytest.raises(ValueError, match="not symmetric"):
        oem_kvn([CREATED], np.ones((1, 6)), cov, object_name="x", object_id="1",
                creation_utc=CREATED)


def test_oem_epochs_must_increase():
    with pytest.raises(ValueError, match="increase"):
        oem_kvn([CREATED, CREATED], np.ones((2, 6)), object_name="x", object_id="1",
                creation_utc=CREATED)


def test_a_tle_file_reads_back_with_sgp4_to_the_same_sets():
    sets = pd.DataFrame({"name": ["25544"], "tle_line1": [ISS[0]], "tle_line2": [ISS[1]]})
    lines = tle_text(sets).splitlines()
    assert lines[0] == "25544" and len(lines) == 3
    back, want = Satrec.twoline2rv(lines[1], lines[2]), Satrec.twoline2rv(*ISS)
    assert back.satnum == 25544
    for key in ("jdsatepoch", "jdsatepochF", "inclo", "nodeo", "ecco", "argpo", "mo", "no_kozai",
                "bstar"):
        assert getattr(back, key) == getattr(want, key)


def test_a_tle_with_a_wrong_checksum_is_refused():
    bad = ISS[0][:68] + str((int(ISS[0][68]) + 1) % 10)
    sets = pd.DataFrame({"name": ["25544"], "tle_line1": [bad], "tle_line2": [ISS[1]]})
    with pytest.raises(ValueError, match="checksum"):
        tle_text(sets)
