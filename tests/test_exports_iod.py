"""IOD lines (SeeSat-L, G. D. Lewis 1998): the column layout field by field, read back by a
decoder written here from the format's description (not from the writer)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from iod_reader import decode_iod

from algorithms.exports import international_designator, iod_line, iod_lines, mx_code

# Lines of the format's own description (satobs.org/position/IODformat.html, clarified 2002)
# and of a report posted to SeeSat-L (Nov. 2003, angle format 3, epoch J2000).
DOC_EXAMPLE = "12345 98 123A   2007 G 20081122112233444 56 14 1122334+112233 39 S"
SEESAT_EXAMPLE = "23533 95 015A   8305 G 20031120011047590 56 35 2027142-289077 26"
# The description's example in angle format 2, epoch 5: RA 11h 22.334m, Dec +11 deg 22.33',
# position uncertainty 4e-2 arcmin (2.4")
FORMAT2_EXAMPLE = "12345 98 123A   2007 G 20081122112233444 56 25 1122334+112233 46"

def test_the_decoder_reads_the_descriptions_example_field_by_field():
    f = decode_iod(DOC_EXAMPLE)
    assert (f["object"], f["intl"], f["station"], f["status"]) == ("12345", "98 123A  ",
                                                                  "2007", "G")
    assert f["t"] == pd.Timestamp("2008-11-22T11:22:33.444", tz="UTC")
    assert f["time_unc_s"] == pytest.approx(0.05)  # 5 * 10**(6-8) s
    assert (f["angle"], f["epoch"]) == ("1", "4")  # HHMMSSs+DDMMSS, B1950
    assert f["ra_deg"] == pytest.approx(15 * (11 + 22 / 60 + 33.4 / 3600))
    assert f["dec_deg"] == pytest.approx(11 + 22 / 60 + 33 / 3600)
    assert f["sigma_arcsec"] == pytest.approx(30.0)  # 3 * 10**(9-8) arcsec


def test_the_decoder_reads_a_seesat_report():
    f = decode_iod(SEESAT_EXAMPLE)
    assert f["t"] == pd.Timestamp("2003-11-20T01:10:47.590", tz="UTC")
    assert (f["angle"], f["epoch"], f["station"]) == ("3", "5", "8305")
    assert f["ra_deg"] == pytest.approx(15 * (20 + 27.142 / 60))
    assert f["dec_deg"] == pytest.approx(-28.9077)
    assert f["sigma_arcsec"] == pytest.approx(0.02 * 3600)  # 2 * 10**(6-8) deg


def test_a_line_in_angle_format_2_has_the_descriptions_columns():
    line = iod_line(object_id="12345", intl_designator="98 123A  ", station_number=2007,
                    t_obs=pd.Timestamp("2008-11-22T11:22:33.4441", tz="UTC"),
                    ra_deg=15 * (11 + 22.334 / 60), dec_deg=11 + 22.33 / 60,
                    sigma_arcsec=2.4, time_unc_s=0.05)
    assert line == FORMAT2_EXAMPLE
    f = decode_iod(line)
    assert (f["angle"], f["epoch"]) == ("2", "5")


@pytest.mark.parametrize("value, code", [(0.05, "56"), (0.0123, "26"), (1e-8, "10"),
                                         (0.0, "10"), (2.0, "28"), (90.0, "99")])
def test_an_uncertainty_is_rounded_up_to_the_next_mx(value, code):
    assert mx_code(value) == code


def test_an_uncertainty_beyond_mx_is_refused():
    with pytest.raises(ValueError, match="at most 9e1"):
        mx_code(91.0)


def test_the_international_designation_comes_from_the_tle():
    line1 = "1 25544U 98067A   08264.51782528 -.00002182  00000-0 -11606-4 0  2927"
    assert international_designator(line1) == "98 067A  "
    assert international_designator("1 90001U          12296.93245370") == " " * 9


def _observations(n=200, seed=3):
    rng = np.random.default_rng(seed)
    t0 = pd.Timestamp("2012-10-22T22:21:00", tz="UTC")
    ra = rng.uniform(0, 360, n)
    ra[:3] = [0.0, 359.99999999, 359.9999]  # round to 24h, wraps to 0h
    dec = rng.uniform(-89.9, 89.9, n)
    dec[3:6] = [-0.000001, -0.0002, 0.0]  # a sign that rounds away
    return pd.DataFrame({
        "object_id": rng.choice(["90001", "25544", "7"], n), "intl_designator": " " * 9,
        "t_obs": t0 + pd.to_timedelta(rng.uniform(0, 3600, n), unit="s"),
        "ra_deg": ra, "dec_deg": dec, "sigma_arcsec": rng.uniform(0.3, 80, n),
        "time_unc_s": rng.choice([0.0, 0.001, 0.03, 1.2], n)})


def test_lines_parse_back_to_the_same_numbers_within_the_formats_resolution():
    obs = _observations()
    lines = iod_lines(obs, station_number=1234).splitlines()
    assert len(lines) == len(obs)
    back = pd.DataFrame([decode_iod(x) for x in lines])
    want = obs.assign(t=pd.to_datetime(obs.t_obs)).sort_values(["t", "object_id"])
    assert (back.station == "1234").all() and (back.angle == "2").all()
    assert (back.epoch == "5").all()
    assert list(back.object.astype(int)) == list(want.object_id.astype(int))
    dt_ms = (back.t.to_numpy() - want.t.to_numpy()) / np.timedelta64(1, "ms")
    assert np.abs(dt_ms).max() <= 0.5  # times to 1 ms
    # format 2 steps: 0.001 min of time in RA (0.9" on the equator), 0.01' in Dec (0.6")
    d_ra = (back.ra_deg.to_numpy() - want.ra_deg.to_numpy() + 180) % 360 - 180
    assert np.abs(d_ra * 3600).max() <= 0.45 + 0.01
    assert np.abs(back.dec_deg.to_numpy() - want.dec_deg.to_numpy()).max() * 3600 <= 0.3 + 0.01
    # uncertainties never understated, at most one mantissa step above
    s, s0 = back.sigma_arcsec.to_numpy(), want.sigma_arcsec.to_numpy()
    assert (s >= s0 * (1 - 1e-9)).all() and (s <= s0 * 2 + 1e-9).all()
    tu, tu0 = back.time_unc_s.to_numpy(), np.maximum(want.time_unc_s.to_numpy(), 0.0005)
    assert (tu >= tu0 * (1 - 1e-9)).all() and (tu <= tu0 * 2 + 1e-9).all()


def test_a_time_uncertainty_of_zero_says_the_half_millisecond_of_the_time_field():
    line = iod_line(object_id="90001", intl_designator=" " * 9, station_number=1,
                    t_obs="2012-10-22T22:21:00Z", ra_deg=10, dec_deg=10, sigma_arcsec=1,
                    time_unc_s=0.0)
    assert decode_iod(line)["time_unc_s"] == pytest.approx(0.0005)


def test_an_unknown_time_uncertainty_leaves_the_field_blank():
    line = iod_line(object_id="90001", intl_designator=" " * 9, station_number=1,
                    t_obs="2012-10-22T22:21:00Z", ra_deg=10, dec_deg=10, sigma_arcsec=1,
                    time_unc_s=float("nan"))
    assert line[41:43] == "  " and np.isnan(decode_iod(line)["time_unc_s"])


@pytest.mark.parametrize("kwargs, match", [
    (dict(object_id="A1234x"), "at most five digits"),
    (dict(station_number=12345), "four digits"),
    (dict(dec_deg=91.0), "outside"),
    (dict(sky="S"), "sky condition"),
])
def test_bad_values_are_refused_naming_the_problem(kwargs, match):
    args = dict(object_id="90001", intl_designator=" " * 9, station_number=1,
                t_obs="2012-10-22T22:21:00Z", ra_deg=10.0, dec_deg=10.0, sigma_arcsec=1.0,
                time_unc_s=0.01)
    with pytest.raises(ValueError, match=match):
        iod_line(**{**args, **kwargs})
