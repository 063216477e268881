"""``skyrange export``: a simulated night's tracks and orbits (tables made from the simulator's
truth with the schemas of issue 18) exported in each format, read back by independent parsers
to the tables' numbers; and the errors a newcomer meets."""

from __future__ import annotations

import re
import shutil

import astropy.units as u
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from astropy.coordinates import GCRS, ITRS, TEME, CartesianRepresentation, EarthLocation
from astropy.time import Time
from iod_reader import decode_iod
from sgp4.api import Satrec

from geometry.orbits import read_tles, tle_checksum
from pipelines.cli import main
from pipelines.simulate import get_scenario, simulate_night
from schemas import Archive, conform_table, read_raw_header, write_table

ndm_io = pytest.importorskip("ccsds_ndm.ndm_io")
NIGHT = "2012-10-22"


def _gcrs(xyz_km, t: Time, frame=ITRS) -> np.ndarray:
    rep = CartesianRepresentation(np.asarray(xyz_km).T * u.km)
    g = frame(rep, obstime=t).transform_to(GCRS(obstime=t))
    return g.cartesian.xyz.to_value(u.km).T


def _directions(truth, station) -> tuple[np.ndarray, np.ndarray]:
    t = Time(list(truth.t_mid.dt.tz_localize(None).astype(str)), scale="utc")
    site = EarthLocation.from_geodetic(station.lon_deg, station.lat_deg, station.height_m)
    obj = truth[["x_ecef_lt_km", "y_ecef_lt_km", "z_ecef_lt_km"]].to_numpy()
    here = np.tile(site.get_itrs().cartesian.xyz.to_value(u.km), (len(truth), 1))
    d = _gcrs(obj, t) - _gcrs(here, t)
    ra = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360
    return ra, np.degrees(np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1)))


def _renumber(line: str, number: int) -> str:
    line = f"{line[:2]}{number:05d}{line[7:68]}"
    return line + str(tle_checksum(line))


def _tables(archive: Archive):
    """detections (with the true-time columns), tracks, track_detections and orbits of the
    simulated pass: the first six pairs are track T0001 of the catalog's object, the rest
    T0002 of an uncorrelated 90002 (its element set renumbered)."""
    m = archive.manifest(NIGHT)
    truth = pd.read_parquet(archive.path("truth_objects", night=NIGHT)).sort_values("t_mid")
    truth = truth.reset_index(drop=True)
    frames = truth.pair_id.str.split("__", expand=True)
    det = pd.DataFrame({
        "night": NIGHT, "pair_id": truth.pair_id, "t_mid": truth.t_mid,
        "left_frame": frames[0], "right_frame": frames[1], "x_left": truth.left_xc,
        "y_left": truth.left_yc, "x_right": truth.right_xc, "y_right": truth.right_yc,
        "x_ecef_km": truth.x_ecef_km, "y_ecef_km": truth.y_ecef_km,
        "z_ecef_km": truth.z_ecef_km, "range_left_km": truth.range_left_km,
        "range_right_km": truth.range_right_km, "epipolar_dist_px": 0.2,
        "sigma_range_km": 8.0, "object_id": truth.object_id, "sigma_time_px": 0.0})
    ra_l, dec_l = _directions(truth, m.left)
    ra_r, dec_r = _directions(truth, m.right)
    cut = np.where(np.arange(len(truth)) == 2, "edge", None)
    det = det.assign(
        t_obs=truth.t_mid + pd.to_timedelta(np.where(cut == "edge", 1.2345, 0), unit="s"),
        ra_left_deg=ra_l, dec_left_deg=dec_l, ra_right_deg=ra_r, dec_right_deg=dec_r,
        sigma_left_arcsec=1.1, sigma_right_arcsec=1.3,
        sigma_along_arcsec=np.where(cut == "edge", 7.5, np.nan), cut=cut)
    table = conform_table("detections", det)
    path = archive.path("detections", night=NIGHT)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    t_obs = table.column("t_obs").to_pandas()
    track = np.where(np.arange(len(truth)) < 6, "T0001", "T0002")
    write_table("track_detections", pd.DataFrame({
        "track_id": track, "pair_id": truth.pair_id, "x_left": truth.left_xc,
        "y_left": truth.left_yc, "t_obs": t_obs, "object_id": truth.object_id}),
        archive.path("track_detections", night=NIGHT))
    ids = {"T0001": "90001", "T0002": "90002"}
    write_table("tracks", pd.DataFrame([{
        "track_id": k, "object_id": ids[k], "correlated": k == "T0001", "region": "SAO54449",
        "n_detections": int((track == k).sum()), "t_start": t_obs[track == k].min(),
        "t_end": t_obs[track == k].max(), "status": "ok", "reason": None} for k in ids]),
        archive.path("tracks", night=NIGHT))
    (tle,) = read_tles(archive.path("tle", night=NIGHT))
    rows = []
    for k, number in ids.items():
        epoch = t_obs[track == k].min()
        t = Time(epoch.tz_localize(None).isoformat(), scale="utc")
        sat = Satrec.twoline2rv(tle.line1, tle.line2)
        _, r, v = sat.sgp4(t.jd1, t.jd2)
        rotation = _gcrs(np.eye(3) * 1e4, t, TEME).T / 1e4  # TEME -> GCRS, both geocentric
        r_g, v = rotation @ np.array(r), rotation @ np.array(v)
        a = np.r_[[0.3] * 3, [3e-4] * 3][:, None] * np.random.default_rng(int(number)).normal(
            size=(6, 6))
        rows.append({"track_id": k, "object_id": number, "correlated": k == "T0001",
                     "status": "ok", "reason": None, "epoch": epoch, "x_km": r_g[0],
                     "y_km": r_g[1], "z_km": r_g[2], "vx_km_s": v[0], "vy_km_s": v[1],
                     "vz_km_s": v[2], "covariance": list((a @ a.T).ravel()),
                     "n_obs": int((track == k).sum()) * 2, "rms_weighted": 1.0,
                     "rms_3d_km": 3.0, "tle_line1": _renumber(tle.line1, int(number)),
                     "tle_line2": _renumber(tle.line2, int(number)),
                     "cat_radial_rms_km": None, "cat_intrack_rms_km": None,
                     "cat_crosstrack_rms_km": None, "flag": None})
    write_table("orbits", pd.DataFrame(rows), archive.path("orbits", night=NIGHT))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    root = tmp_path_factory.mktemp("export") / "archive"
    archive = Archive(root)
    simulate_night(archive, get_scenario("small"), seed=1, night=NIGHT, workers=1)
    _tables(archive)
    return root


@pytest.fixture
def archive(simulated, tmp_path):
    root = tmp_path / "archive"
    shutil.copytree(simulated, root)
    return Archive(root)


def _export(archive, capsys, *args):
    code = main(["--archive", str(archive.root), "export", NIGHT, *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _observations(archive, station_side):
    det = pq.read_table(archive.path("detections", night=NIGHT)).to_pandas()
    return det, f"ra_{station_side}_deg", f"dec_{station_side}_deg"


def test_iod_files_per_station_decode_to_the_detections(archive, capsys):
    code, out, _ = _export(archive, capsys, "--format", "iod")
    assert code == 0 and "no cospar_id" in out  # warned: station number 9999
    m = archive.manifest(NIGHT)
    for side, st in (("left", m.left), ("right", m.right)):
        path = archive.path("export_iod", night=NIGHT, station=st.id, object="all")
        lines = path.read_text().splitlines()
        det, ra, dec = _observations(archive, side)
        det = det.sort_values("t_obs").reset_index(drop=True)
        assert len(lines) == len(det)
        for line, d in zip(lines, det.itertuples(), strict=True):
            f = decode_iod(line)
            assert f["station"] == "9999" and (f["angle"], f["epoch"]) == ("2", "5")
            assert abs((f["t"] - d.t_obs).total_seconds()) <= 0.0005
            assert abs((f["ra_deg"] - getattr(d, ra) + 180) % 360 - 180) * 3600 <= 0.46
            assert abs(f["dec_deg"] - getattr(d, dec)) * 3600 <= 0.31
            sigma = max(getattr(d, f"sigma_{side}_arcsec"), np.nan_to_num(d.sigma_along_arcsec))
            assert sigma <= f["sigma_arcsec"] <= 2 * sigma
            frame = d.left_frame if side == "left" else d.right_frame
            h = read_raw_header(archive.path("raw_frame", night=NIGHT, station=st.id,
                                             frame=frame))
            assert max(h.time_unc_s, 0.0005) <= f["time_unc_s"] <= 2 * max(h.time_unc_s, 0.0005)
        assert {decode_iod(x)["object"] for x in lines} == {"90001", "90002"}


def test_iod_station_numbers_come_from_the_manifests_cospar_id(archive, capsys):
    path = archive.path("night_manifest", night=NIGHT)
    path.write_text(path.read_text().replace('side = "left"', 'side = "left"\ncospar_id = 4171'))
    code, out, _ = _export(archive, capsys, "--format", "iod")
    assert code == 0 and "feleacu has no cospar_id" not in out and "marisel" in out
    lines = archive.path("export_iod", night=NIGHT, station="feleacu",
                         object="all").read_text().splitlines()
    assert {decode_iod(x)["station"] for x in lines} == {"4171"}


def test_tdm_per_track_and_station_parses_back_to_the_tables(archive, capsys):
    assert _export(archive, capsys, "--format", "tdm")[0] == 0
    m = archive.manifest(NIGHT)
    links = pd.read_parquet(archive.path("track_detections", night=NIGHT))
    for side, st in (("left", m.left), ("right", m.right)):
        det, ra, dec = _observations(archive, side)
        for track in ("T0001", "T0002"):
            path = archive.path("export_tdm", night=NIGHT, station=st.id, track=track)
            seg = ndm_io.NdmIo().from_path(path).body.segment[0]
            assert (seg.metadata.track_id, seg.metadata.participant_1) == (track, st.id)
            assert seg.metadata.integration_interval == 5.0  # the schedule's exposure
            mine = det[det.pair_id.isin(links.pair_id[links.track_id == track])]
            got = {}
            for o in seg.data.observation:
                for key in ("angle_1", "angle_2", "range"):
                    v = getattr(o, key)
                    if v is not None:
                        got.setdefault(o.epoch, {})[key] = getattr(v, "value", v)
            assert len(got) == len(mine)
            for (epoch, g), d in zip(sorted(got.items()), mine.sort_values("t_obs").itertuples(),
                                     strict=True):
                assert abs((pd.Timestamp(epoch, tz="UTC") - d.t_obs).total_seconds()) < 1e-3
                assert abs(g["angle_1"] - getattr(d, ra)) * 3600 < 0.01
                assert abs(g["angle_2"] - getattr(d, dec)) * 3600 < 0.01
                assert abs(g["range"] - getattr(d, f"range_{side}_km")) * 1000 < 1.0


def test_oem_per_orbit_parses_back_to_the_fitted_state_and_covariance(archive, capsys):
    assert _export(archive, capsys, "--format", "oem")[0] == 0
    orbits = pd.read_parquet(archive.path("orbits", night=NIGHT))
    names = ["x", "y", "z", "x_dot", "y_dot", "z_dot"]
    for o in orbits.itertuples():
        seg = ndm_io.NdmIo().from_path(archive.path("export_oem", night=NIGHT,
                                                    track=o.track_id)).body.segment[0]
        assert seg.metadata.object_name == ("90001" if o.correlated else "UCT 90002")
        states = seg.data.state_vector
        links = pd.read_parquet(archive.path("track_detections", night=NIGHT))
        times = sorted(set(links.t_obs[links.track_id == o.track_id]))
        assert [pd.Timestamp(sv.epoch, tz="UTC").round("ms") for sv in states] == [
            t.round("ms") for t in times]
        sv = states[0]  # the fit's epoch is the track's first detection here
        want = [o.x_km, o.y_km, o.z_km, o.vx_km_s, o.vy_km_s, o.vz_km_s]
        got = [getattr(sv, k).value for k in names]
        assert np.abs(np.subtract(got[:3], want[:3])).max() * 1000 < 1.0
        assert np.abs(np.subtract(got[3:], want[3:])).max() * 1e6 < 1.0
        cov = np.reshape(o.covariance, (6, 6))
        (c,) = seg.data.covariance_matrix
        for i in range(6):
            for j in range(i + 1):
                assert getattr(c, f"c{names[i]}_{names[j]}").value == pytest.approx(cov[i, j],
                                                                                    rel=1e-9)


def test_oem_states_at_the_detection_times_follow_the_orbit(archive, capsys):
    """Propagated by the fit's force model; here the orbit is an SGP4 state, so SGP4 itself
    (TEME -> GCRS by astropy) is the independent check, over the pass's minutes."""
    assert _export(archive, capsys, "--format", "oem")[0] == 0
    orbits = pd.read_parquet(archive.path("orbits", night=NIGHT))
    for o in orbits.itertuples():
        seg = ndm_io.NdmIo().from_path(archive.path("export_oem", night=NIGHT,
                                                    track=o.track_id)).body.segment[0]
        sat = Satrec.twoline2rv(o.tle_line1, o.tle_line2)
        for sv in seg.data.state_vector[1:]:
            t = Time(pd.Timestamp(sv.epoch).to_datetime64(), scale="utc")
            _, r, _ = sat.sgp4(t.jd1, t.jd2)
            rotation = _gcrs(np.eye(3) * 1e4, t, TEME).T / 1e4
            got = np.array([sv.x.value, sv.y.value, sv.z.value])
            assert np.linalg.norm(got - rotation @ np.array(r)) < 0.5  # km


def test_tle_file_reads_back_with_sgp4(archive, capsys):
    assert _export(archive, capsys, "--format", "tle")[0] == 0
    lines = archive.path("export_tle", night=NIGHT, object="all").read_text().splitlines()
    orbits = pd.read_parquet(archive.path("orbits", night=NIGHT))
    assert lines[0::3] == ["90001", "UCT 90002"]
    for k, o in enumerate(orbits.itertuples()):
        back = Satrec.twoline2rv(lines[3 * k + 1], lines[3 * k + 2])
        want = Satrec.twoline2rv(o.tle_line1, o.tle_line2)
        assert back.satnum == int(o.object_id)
        assert (back.inclo, back.no_kozai, back.jdsatepoch) == (want.inclo, want.no_kozai,
                                                                want.jdsatepoch)


def test_object_chooses_one_objects_tracks(archive, capsys):
    assert _export(archive, capsys, "--format", "tdm", "--object", "90002")[0] == 0
    assert [r.id["track"] for r in archive.find("export_tdm", night=NIGHT)] == ["T0002"] * 2
    assert _export(archive, capsys, "--format", "tle", "--object", "90002")[0] == 0
    text = archive.path("export_tle", night=NIGHT, object="90002").read_text()
    assert text.splitlines()[0] == "UCT 90002" and len(text.splitlines()) == 3


def test_out_writes_elsewhere_and_leaves_the_archive_alone(archive, capsys, tmp_path):
    out = tmp_path / "mine"
    code, stdout, _ = _export(archive, capsys, "--format", "oem", "--out", str(out))
    assert code == 0 and sorted(p.name for p in out.iterdir()) == ["T0001.oem", "T0002.oem"]
    assert not archive.find("export_oem", night=NIGHT) and str(out) in stdout


def test_a_full_export_removes_the_files_of_tracks_that_are_gone(archive, capsys):
    assert _export(archive, capsys, "--format", "oem")[0] == 0
    stale = archive.path("export_oem", night=NIGHT, track="T0009")
    stale.write_text("old")
    code, out, _ = _export(archive, capsys, "--format", "oem")
    assert code == 0 and not stale.exists() and "removed" in out


@pytest.mark.parametrize("remove, fmt, message", [
    ("tracks", "iod", "no tracks table .* run the tracks stage first"),
    ("orbits", "oem", "no orbits table .* run the orbits stage first"),
    ("orbits", "tle", "run the orbits stage first"),
    ("detections", "tdm", "run the triangulate stage first"),
])
def test_a_missing_table_names_the_stage_to_run(archive, capsys, remove, fmt, message):
    archive.path(remove, night=NIGHT).unlink()
    code, _, err = _export(archive, capsys, "--format", fmt)
    assert code == 2 and re.search(message, err), err


def test_an_unknown_object_is_a_clear_error(archive, capsys):
    code, _, err = _export(archive, capsys, "--format", "iod", "--object", "12345")
    assert code == 2 and "no track of object '12345'" in err and "90001, 90002" in err


def test_detections_without_true_times_are_a_clear_error(archive, capsys):
    path = archive.path("detections", night=NIGHT)
    pq.write_table(pq.read_table(path).drop_columns(["t_obs", "cut"]), path)
    code, _, err = _export(archive, capsys, "--format", "iod")
    assert code == 2 and "lacks t_obs, cut" in err and "triangulate stage again" in err


def test_an_unknown_night_is_a_clear_error(archive, capsys):
    code = main(["--archive", str(archive.root), "export", "2099-01-01", "--format", "iod"])
    assert code == 2 and "2099-01-01" in capsys.readouterr().err


def test_help_describes_every_format(capsys):
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    out = capsys.readouterr().out
    assert all(f in out for f in ("iod", "tdm", "oem", "tle", "--object", "--out", "cospar_id"))
