"""Intrinsic calibration from star pairs (paper Sec. 3.2, eq. 1-3), checked against Table 1.

The paper's own figures are the outside authority here: median/mean of the pair focal lengths
within 0.01 %, their standard deviation within 10 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from algorithms.catalog import CatalogError
from algorithms.focal import (
    DEFAULT_SIDE,
    estimate_focal,
    pair_focal_lengths,
    plot_focal_pairs,
    read_star_table,
    sigma_clipped_mean,
)

TABLE1 = "paper_table1_reference_stars.csv"
#: Paper Sec. 3.2: right (Marisel) median, mean, std of the pair values; left (Feleacu) median.
PAPER_RIGHT_MEDIAN_PX = 79_839.60
PAPER_RIGHT_MEAN_PX = 79_841.47
PAPER_RIGHT_STD_PX = 22.71
PAPER_LEFT_MEDIAN_PX = 79_772.22
REL_TOL_FOCAL = 1e-4   # 0.01 %
REL_TOL_STD = 0.10     # 10 %


@pytest.fixture
def table1(testdata):
    return read_star_table(testdata / TABLE1)


def test_table1_right_camera_matches_the_paper(table1):
    s = table1["right"]
    est = estimate_focal(s.ra_rad, s.dec_rad, s.x, s.y)
    print(f"\nright: median {est.median_px:.2f} (paper {PAPER_RIGHT_MEDIAN_PX}), "
          f"mean {est.mean_px:.2f} (paper {PAPER_RIGHT_MEAN_PX}), "
          f"std {est.std_px:.2f} (paper {PAPER_RIGHT_STD_PX}), robust {est.robust_px:.2f}")
    assert est.pairs == 276
    assert est.median_px == pytest.approx(PAPER_RIGHT_MEDIAN_PX, rel=REL_TOL_FOCAL)
    assert est.mean_px == pytest.approx(PAPER_RIGHT_MEAN_PX, rel=REL_TOL_FOCAL)
    assert est.std_px == pytest.approx(PAPER_RIGHT_STD_PX, rel=REL_TOL_STD)


def test_table1_left_camera_matches_the_paper(table1):
    s = table1["left"]
    est = estimate_focal(s.ra_rad, s.dec_rad, s.x, s.y)
    print(f"\nleft: median {est.median_px:.2f} (paper {PAPER_LEFT_MEDIAN_PX}), "
          f"mean {est.mean_px:.2f}, std {est.std_px:.2f}, robust {est.robust_px:.2f}")
    assert est.pairs == 276
    assert est.median_px == pytest.approx(PAPER_LEFT_MEDIAN_PX, rel=REL_TOL_FOCAL)


def test_table1_reads_both_sides_with_24_stars(table1):
    assert list(table1) == ["left", "right"]
    assert all(len(s) == 24 for s in table1.values())
    assert table1["right"].star[10] == "11"
    # star 1: RA 1h07m59.992s, Dec +30 27' 15.523"
    assert math.degrees(table1["right"].ra_rad[0]) == pytest.approx(
        15 * (1 + 7 / 60 + 59.992 / 3600), abs=1e-12)
    assert math.degrees(table1["right"].dec_rad[0]) == pytest.approx(
        30 + 27 / 60 + 15.523 / 3600, abs=1e-12)


def test_pair_value_is_length_over_tan_of_separation():
    # two stars 0.5 deg apart along the equator, 720 px apart: f = 720 / tan(0.5 deg)
    f = pair_focal_lengths(np.radians([10.0, 10.5]), [0.0, 0.0], [100.0, 820.0], [5.0, 5.0])
    assert f == pytest.approx([720.0 / math.tan(math.radians(0.5))], rel=1e-13)


def test_pairs_come_in_triu_order():
    ra = np.radians([0.0, 0.1, 0.3])
    x = np.array([0.0, 100.0, 300.0])
    f = pair_focal_lengths(ra, np.zeros(3), x, np.zeros(3))
    expected = [(x[j] - x[i]) / math.tan(ra[j] - ra[i]) for i, j in ((0, 1), (0, 2), (1, 2))]
    assert f == pytest.approx(expected, rel=1e-12)


def test_tiny_separations_stay_accurate():
    # 0.1 arcsec apart at dec 60: the cosine law (eq. 3) would lose most digits here
    dec = math.radians(60.0)
    dra = math.radians(0.1 / 3600.0) / math.cos(dec)
    f = pair_focal_lengths([1.0, 1.0 + dra], [dec, dec], [0.0, 0.04], [0.0, 0.0])
    expected = 0.04 / math.tan(math.radians(0.1 / 3600.0))
    assert f[0] == pytest.approx(expected, rel=1e-6)


def test_coincident_stars_are_refused():
    with pytest.raises(ValueError, match="same position"):
        pair_focal_lengths([0.1, 0.1], [0.2, 0.2], [0.0, 1.0], [0.0, 1.0])


def test_sigma_clipped_mean_ignores_an_outlier():
    values = np.r_[np.linspace(99.0, 101.0, 50), 1e6]
    assert sigma_clipped_mean(values) == pytest.approx(100.0, abs=1e-9)


def test_negative_zero_degree_declination_is_negative(tmp_path):
    path = tmp_path / "stars.csv"
    path.write_text("star,ra_h,ra_m,ra_s,dec_d,dec_m,dec_s,cam_x,cam_y\n"
                    "a,1,0,0,-0,30,0,10,20\n"
                    "b,1,0,0,-1,30,0,10,30\n"
                    "c,1,0,0,0,30,0,10,40\n")
    dec = np.degrees(read_star_table(path)["cam"].dec_rad)
    assert dec == pytest.approx([-0.5, -1.5, 0.5], abs=1e-12)


def test_plain_table_is_one_default_side(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("ra_deg,dec_deg,x,y\n10,20,1,2\n10.1,20,50,2\n")
    sides = read_star_table(path)
    assert list(sides) == [DEFAULT_SIDE]
    assert read_star_table(path, side="right")["right"].x.tolist() == [1.0, 50.0]


def test_missing_column_error_names_file_and_column(tmp_path):
    path = tmp_path / "stars.csv"
    path.write_text("star,ra_h,ra_m,ra_s,dec_d,dec_m,left_x,left_y\n1,1,0,0,30,0,1,2\n")
    with pytest.raises(CatalogError, match=r"stars\.csv: missing column 'dec_s'"):
        read_star_table(path)


def test_bad_value_error_names_file_column_and_line(tmp_path):
    path = tmp_path / "stars.csv"
    path.write_text("ra_deg,dec_deg,x,y\n10,20,1,2\n10.1,abc,50,2\n")
    with pytest.raises(CatalogError, match=r"stars\.csv: bad value 'abc' in column 'dec_deg', "
                                           r"line 3"):
        read_star_table(path)


def test_unknown_side_is_refused(table1, testdata):
    with pytest.raises(CatalogError, match="missing column 'middle_x'"):
        read_star_table(testdata / TABLE1, side="middle")


def test_plot_writes_a_png(tmp_path, table1):
    s = table1["right"]
    est = estimate_focal(s.ra_rad, s.dec_rad, s.x, s.y)
    out = plot_focal_pairs(est.values, est.median_px, tmp_path / "fig3.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fig3.png"]  # no temporary file left
