"""The raw frame contract: reader validation, plain and tile-compressed FITS."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from astropy.io import fits
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from schemas import REQUIRED_KEYWORDS, FrameError, read_raw_frame, read_raw_header, write_raw_frame


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("compress", [True, False])
def test_frame_round_trips_losslessly(tmp_path, frame_header, dtype, compress):
    rng = np.random.default_rng(1)
    image = (rng.random((40, 50)) * (250 if dtype == np.uint8 else 60000)).astype(dtype)
    path = write_raw_frame(tmp_path / "f.fits", image, frame_header, compress=compress)
    back, header = read_raw_frame(path)
    assert back.dtype == image.dtype
    assert np.array_equal(back, image)
    assert header == frame_header


def test_writer_puts_the_image_in_the_primary_hdu_by_default(tmp_path, frame_header,
                                                             small_image):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header)
    with fits.open(path) as hdul:
        assert len(hdul) == 1
        assert np.array_equal(hdul[0].data, small_image)
        assert hdul[0].header["FRAMEID"] == frame_header.frame_id


def test_writer_compresses_with_rice_on_request(tmp_path, frame_header, small_image):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header, compress=True)
    with fits.open(path) as hdul:
        assert isinstance(hdul[1], fits.CompImageHDU)
        assert hdul[1].compression_type == "RICE_1"


def test_same_frame_gives_same_bytes(tmp_path, frame_header, small_image):
    a = write_raw_frame(tmp_path / "a.fits", small_image, frame_header).read_bytes()
    b = write_raw_frame(tmp_path / "b.fits", small_image, frame_header).read_bytes()
    assert a == b


def test_header_gives_mid_exposure_and_location(frame_header):
    assert frame_header.t_mid.isot == "2012-10-22T22:21:34.500"
    assert frame_header.location.lat.deg == pytest.approx(46.7101389)
    assert frame_header.location.height.value == pytest.approx(743.0)


def _write_with(tmp_path, frame_header, image, **changes):
    cards = frame_header.to_cards()
    for key, value in changes.items():
        if value is None:
            del cards[key]
        else:
            cards[key] = value
    path = tmp_path / "bad.fits"
    fits.PrimaryHDU(image, header=cards).writeto(path)
    return path


@pytest.mark.parametrize("keyword", sorted(REQUIRED_KEYWORDS))
def test_missing_keyword_is_named_with_the_file(tmp_path, frame_header, small_image, keyword):
    path = _write_with(tmp_path, frame_header, small_image, **{keyword: None})
    with pytest.raises(FrameError, match=rf"raw_frame: .*bad\.fits: missing keyword {keyword}"):
        read_raw_frame(path)


@pytest.mark.parametrize("keyword,value,message", [
    ("TIMESYS", "TAI", "TIMESYS must be 'UTC'"),
    ("EXPTIME", "five", "EXPTIME must be a number"),
    ("EXPTIME", 0.0, "EXPTIME must be > 0"),
    ("DATE-OBS", "22/10/2012", "DATE-OBS is not ISO 8601"),
    ("TIMESRC", "SUNDIAL", "TIMESRC must be one of"),
    ("IMAGETYP", "DARK", "IMAGETYP must be 'LIGHT'"),
    ("STATION", "../etc", "STATION"),
    ("DEC", 123.0, "DEC must be within"),
])
def test_invalid_keyword_value_is_refused(tmp_path, frame_header, small_image, keyword, value,
                                          message):
    path = _write_with(tmp_path, frame_header, small_image, **{keyword: value})
    with pytest.raises(FrameError, match=message):
        read_raw_frame(path)


def test_three_dimensional_image_is_refused(tmp_path, frame_header):
    path = _write_with(tmp_path, frame_header, np.zeros((3, 8, 8), np.uint8))
    with pytest.raises(FrameError, match="2-D grayscale"):
        read_raw_frame(path)


def test_corrupt_file_is_refused_naming_it(tmp_path, frame_header, small_image):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header)
    path.write_bytes(path.read_bytes()[:3000])
    with pytest.raises(FrameError, match=r"f\.fits"):
        read_raw_frame(path)


def test_not_fits_is_refused(tmp_path):
    path = tmp_path / "x.fits"
    path.write_bytes(b"\x89PNG not a fits file")
    with pytest.raises(FrameError, match="not a readable FITS file"):
        read_raw_header(path)


def test_header_reader_reads_compressed_frames(tmp_path, frame_header, small_image):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header, compress=True)
    assert read_raw_header(path) == frame_header


def test_writer_refuses_colour_images(tmp_path, frame_header):
    with pytest.raises(FrameError, match="2-D"):
        write_raw_frame(tmp_path / "f.fits", np.zeros((8, 8, 3), np.uint8), frame_header)


def test_region_keyword_is_optional(tmp_path, frame_header, small_image):
    header = dataclasses.replace(frame_header, region=None)
    _, back = read_raw_frame(write_raw_frame(tmp_path / "f.fits", small_image, header))
    assert back.region is None


@pytest.mark.parametrize("compress", [False, True])
def test_a_truncated_frame_is_refused_even_by_the_header_reader(tmp_path, frame_header,
                                                                 small_image, compress):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header, compress=compress)
    whole = path.read_bytes()
    path.write_bytes(whole[:len(whole) - 2881])
    with pytest.raises(FrameError, match=r"f\.fits.*truncated.*the file has \d+ bytes"):
        read_raw_header(path)
    with pytest.raises(FrameError, match=r"f\.fits"):
        read_raw_frame(path)


_TEXT = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=40)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(instrume=_TEXT, telescop=_TEXT, ra=st.floats(0, 359.999), focal=st.floats(1.0, 1e6),
       unc=st.floats(0, 10), extra=st.one_of(st.integers(-10**12, 10**12), st.booleans(),
                                              st.floats(allow_nan=False, allow_infinity=False),
                                              _TEXT))
def test_the_fast_header_reader_agrees_with_astropy(tmp_path, frame_header, small_image,
                                                     instrume, telescop, ra, focal, unc,
                                                     extra):
    from schemas.fits_plain import plain_header
    from schemas.frames import parse_header

    h = dataclasses.replace(frame_header, instrume=instrume, telescop=telescop, ra_deg=ra,
                            focal_px=focal, time_unc_s=unc)
    cards = fits.Header()
    cards["EXTRAKEY"] = extra
    cards["COMMENT"] = "a comment card / with a slash"
    path = write_raw_frame(tmp_path / "f.fits", small_image, h, extra=cards)
    fast = plain_header(path)
    assert fast is not None
    with fits.open(path) as hdul:
        slow = hdul[0].header
        # astropy misreads a string holding '' just before a slash ("'/" comes back "'"):
        # the fast reader follows the FITS standard there; compare where astropy does too
        assume(slow["INSTRUME"] == instrume.rstrip(" ")
               and slow["TELESCOP"] == telescop.rstrip(" "))
        assert fast["EXTRAKEY"] == slow["EXTRAKEY"]
        assert type(fast["EXTRAKEY"]) is type(slow["EXTRAKEY"])
        assert parse_header(fast, path) == parse_header(slow, path)


def test_the_fast_header_reader_reads_a_quote_before_a_slash_as_the_standard_says():
    """FITS 4.0 sec. 4.2.1.1: '' in a string is one quote, and a slash inside the quotes is
    text. (astropy 7 reads TELESCOP= '''/     ' as "'": the fast reader is the right one.)"""
    from schemas.fits_plain import card_value

    assert card_value("'''/     '           / telescope") == "'/"
    assert card_value("'a/b' / c") == "a/b"


def test_a_long_string_card_is_read_by_astropy_the_same(tmp_path, frame_header, small_image):
    from schemas.fits_plain import plain_header

    long = dataclasses.replace(frame_header, telescop=("a telescope " * 12).strip())  # CONTINUE
    path = write_raw_frame(tmp_path / "f.fits", small_image, long)
    assert plain_header(path) is None
    assert read_raw_header(path) == long
