"""Importers: Tycho-2 catalog.dat (CDS I/259 byte-by-byte format) and CSV star lists."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from algorithms.catalog import (
    CatalogError,
    LocalCatalog,
    import_csv,
    import_tycho2,
    tycho2_designation,
    tycho2_star_id,
)

# Four records in the Tycho-2 main catalogue format (206 bytes, 32 fields split by '|'):
# a normal star, a pflag 'X' star (observed position only), a photocentre 'P' star near
# RA 360 / Dec -90 with BT only, and a bright HIP star.
TYCHO2_LINES = [
    "0001 00008 1| |  2.31750494|  2.23184345|  -16.3|   -9.0| 68| 73| 1.7| 1.8|1958.89|1951.94|"
    " 4|1.0|1.0|0.9|1.0|12.146|0.158|12.146|0.223|999| |         |  2.31754222|  2.23186444|"
    "1.67|1.54| 88.0|100.8| |-0.2",
    "0001 00016 1|X|            |            |       |       |   |   |    |    |       |       |"
    "  |   |   |   |   |12.921|0.335|12.100|0.243|999| |         | 42.53913278|  1.73861944|"
    "1.60|1.40|131.0|119.2| | 0.0",
    "9537 12121 2|P|359.99123456|-89.51234567|   12.5| -100.0| 30| 40| 2.0| 2.1|1980.12|1981.34|"
    " 3|1.1|1.2|1.3|1.4|11.020|0.100|      |     |999| |         |359.99120000|-89.51230000|"
    "1.50|1.60| 70.0| 80.0| |-0.1",
    "4662 01234 1| |101.28715533|-16.71611586| -546.0|-1223.1|  1|  1| 0.6| 0.6|1991.25|1991.25|"
    " 2|0.1|0.1|0.1|0.1| 1.905|0.010| 1.905|0.009|999|T| 32349AB |101.28721500|-16.71623400|"
    "1.25|1.25|  0.5|  0.5| | 0.0",
]


@pytest.fixture
def catalog_dat(tmp_path):
    assert all(len(line) == 206 and line.count("|") == 31 for line in TYCHO2_LINES)
    path = tmp_path / "catalog.dat"
    path.write_text("\r\n".join(TYCHO2_LINES) + "\r\n")
    return path


def read_all(path):
    with LocalCatalog(path) as cat:
        return cat.query_cone(0.0, 0.0, 180.0).set_index("star_id")


def test_tycho2_import_reads_positions_motions_and_magnitudes(catalog_dat, tmp_path):
    assert import_tycho2(catalog_dat, tmp_path / "t.parquet") == 4
    got = read_all(tmp_path / "t.parquet")
    star = got.loc[tycho2_star_id(1, 8, 1)]
    assert (star.ra_deg, star.dec_deg) == (2.31750494, 2.23184345)
    assert (star.pm_ra_cosdec_mas_yr, star.pm_dec_mas_yr) == pytest.approx((-16.3, -9.0))
    assert star.epoch_jyear == 2000.0 and star.mag == pytest.approx(12.146)
    assert star.catalog == "tycho2"
    bright = got.loc[tycho2_star_id(4662, 1234, 1)]
    assert bright.pm_dec_mas_yr == pytest.approx(-1223.1) and bright.mag == pytest.approx(1.905)


def test_tycho2_x_star_uses_the_observed_position_and_epoch(catalog_dat, tmp_path):
    import_tycho2(catalog_dat, tmp_path / "t.parquet")
    star = read_all(tmp_path / "t.parquet").loc[tycho2_star_id(1, 16, 1)]
    assert (star.ra_deg, star.dec_deg) == (42.53913278, 1.73861944)
    assert star.epoch_jyear == pytest.approx(1991.5)  # 1990 + mean(1.60, 1.40)
    assert np.isnan(star.pm_ra_cosdec_mas_yr) and np.isnan(star.pm_dec_mas_yr)


def test_tycho2_magnitude_falls_back_to_bt(catalog_dat, tmp_path):
    import_tycho2(catalog_dat, tmp_path / "t.parquet")
    star = read_all(tmp_path / "t.parquet").loc[tycho2_star_id(9537, 12121, 2)]
    assert star.mag == pytest.approx(11.02)
    assert (star.ra_deg, star.dec_deg) == (359.99123456, -89.51234567)


def test_tycho2_ids_round_trip_to_designations():
    assert tycho2_designation(tycho2_star_id(1, 13, 1)) == "TYC 1-13-1"
    assert tycho2_designation(int(tycho2_star_id(9537, 12121, 3))) == "TYC 9537-12121-3"


def test_tycho2_chunking_and_gzip_do_not_change_the_output(catalog_dat, tmp_path):
    gz = tmp_path / "catalog.dat.gz"
    gz.write_bytes(gzip.compress(catalog_dat.read_bytes()))
    import_tycho2(catalog_dat, tmp_path / "one.parquet")
    import_tycho2(gz, tmp_path / "chunks.parquet", chunk_rows=1)
    assert (tmp_path / "one.parquet").read_bytes() == (tmp_path / "chunks.parquet").read_bytes()


def test_tycho2_line_with_wrong_field_count_is_refused(tmp_path):
    path = tmp_path / "catalog.dat"
    path.write_text(TYCHO2_LINES[0] + "\n" + TYCHO2_LINES[1][:60] + "\n")
    with pytest.raises(CatalogError, match=r"catalog\.dat: line 2: .*expected 32"):
        import_tycho2(path, tmp_path / "t.parquet")
    assert not (tmp_path / "t.parquet").exists()


def test_tycho2_bad_number_names_line_and_field(tmp_path):
    path = tmp_path / "catalog.dat"
    path.write_text(TYCHO2_LINES[0].replace("12.146|0.158", "12.1x6|0.158") + "\n")
    with pytest.raises(CatalogError, match=r"line 1: bad value '12.1x6' in field 'BTmag'"):
        import_tycho2(path, tmp_path / "t.parquet")


def test_tycho2_missing_mean_position_is_refused(tmp_path):
    path = tmp_path / "catalog.dat"
    path.write_text(TYCHO2_LINES[1].replace("|X|", "| |") + "\n")
    with pytest.raises(CatalogError, match=r"line 1: empty value in field 'RAmdeg'"):
        import_tycho2(path, tmp_path / "t.parquet")


def test_csv_import_maps_columns_and_fills_defaults(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("id,RA,DEC,V,note\n17,10.5,-5.25,11.2,a\n18,359.9,80.0,,b\n")
    n = import_csv(src, tmp_path / "c.parquet", ra_col="RA", dec_col="DEC", mag_col="V",
                   id_col="id", epoch_jyear=2012.809, catalog="ucac")
    got = read_all(tmp_path / "c.parquet")
    assert n == 2 and got.index.tolist() == [17, 18]
    assert got.loc[17, "ra_deg"] == 10.5 and got.loc[17, "dec_deg"] == -5.25
    assert np.isnan(got.loc[18, "mag"]) and np.isnan(got.loc[18, "pm_dec_mas_yr"])
    assert (got["epoch_jyear"] == 2012.809).all() and (got["catalog"] == "ucac").all()


def test_csv_without_id_column_numbers_the_rows(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("ra_deg,dec_deg,mag\n1,2,10\n3,4,11\n5,6,12\n")
    import_csv(src, tmp_path / "c.parquet", chunk_rows=2)
    assert read_all(tmp_path / "c.parquet").index.tolist() == [0, 1, 2]


def test_csv_missing_column_names_file_and_column(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("ra_deg,mag\n1,10\n")
    with pytest.raises(CatalogError, match=r"stars\.csv: missing column 'dec_deg'"):
        import_csv(src, tmp_path / "c.parquet")


def test_csv_nan_coordinate_names_file_column_and_line(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("ra_deg,dec_deg,mag\n1,2,10\n3,nan,11\n")
    with pytest.raises(CatalogError, match=r"stars\.csv: line 3: bad value 'nan' in column "
                                           r"'dec_deg'"):
        import_csv(src, tmp_path / "c.parquet")


GAIA_IDS = [4295806720, 6917528997577384320, 2**53 + 1, 2**63 - 1, 5937173300407375616]


def gaia_csv(path, ids):
    """A Gaia DR3-like CSV: ``source_id`` (19 digits, above 2**53) and positions."""
    rows = [f"{sid},{(7.3 * k) % 360:.4f},{(k % 170) - 85 + 0.5:.4f},{10 + k % 5}"
            for k, sid in enumerate(ids)]
    path.write_text("source_id,ra,dec,phot_g_mean_mag\n" + "\n".join(rows) + "\n")
    return path


def import_gaia(src, out, **kw):
    return import_csv(src, out, ra_col="ra", dec_col="dec", mag_col="phot_g_mean_mag",
                      id_col="source_id", **kw)


def test_csv_gaia_source_ids_round_trip_exactly(tmp_path):
    import_gaia(gaia_csv(tmp_path / "gaia.csv", GAIA_IDS), tmp_path / "c.parquet")
    got = read_all(tmp_path / "c.parquet")
    assert got.index.dtype == np.int64
    assert sorted(int(i) for i in got.index) == sorted(GAIA_IDS)


def test_csv_many_ids_above_2_to_53_survive_chunked_import(tmp_path):
    ids = np.random.default_rng(14).integers(2**53, 2**63 - 1, size=1278, dtype=np.int64)
    ids = sorted({int(i) for i in ids})
    import_gaia(gaia_csv(tmp_path / "gaia.csv", ids), tmp_path / "c.parquet", chunk_rows=100)
    assert sorted(int(i) for i in read_all(tmp_path / "c.parquet").index) == ids


def test_csv_id_with_a_zero_fraction_is_the_integer(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra_deg,dec_deg,mag\n17.0,1,2,10\n 6917528997577384320.00 ,3,4,11\n")
    import_csv(src, tmp_path / "c.parquet", id_col="id")
    assert read_all(tmp_path / "c.parquet").index.tolist() == [17, 6917528997577384320]


def test_csv_non_integer_id_is_refused_naming_line_and_value(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra_deg,dec_deg,mag\n17,1,2,10\nTYC 1234-567-1,3,4,11\n")
    with pytest.raises(CatalogError, match=r"stars\.csv: line 3: bad value 'TYC 1234-567-1' in "
                                           r"column 'id' \(star_id is an int64"):
        import_csv(src, tmp_path / "c.parquet", id_col="id")


def test_csv_id_in_exponent_notation_is_refused(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra_deg,dec_deg,mag\n6.917528997577384e+18,1,2,10\n")
    with pytest.raises(CatalogError, match=r"line 2: bad value '6\.917528997577384e\+18'"):
        import_csv(src, tmp_path / "c.parquet", id_col="id")


def test_csv_id_beyond_int64_is_refused(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text(f"id,ra_deg,dec_deg,mag\n{2**63},1,2,10\n")
    with pytest.raises(CatalogError, match=r"line 2: .* \(does not fit int64"):
        import_csv(src, tmp_path / "c.parquet", id_col="id")


def test_csv_blank_id_is_refused(tmp_path):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra_deg,dec_deg,mag\n17,1,2,10\n,3,4,11\n")
    with pytest.raises(CatalogError, match=r"line 3: empty value in column 'id'"):
        import_csv(src, tmp_path / "c.parquet", id_col="id")
