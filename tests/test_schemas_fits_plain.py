"""The astropy-free frame reader (schemas.fits_plain) gives astropy's pixels, or leaves the file
to astropy."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.io import fits

from schemas import read_raw_frame, write_raw_frame
from schemas.fits_plain import plain_cards, plain_image


def _astropy_image(path) -> np.ndarray:
    with fits.open(path, memmap=False) as hdul:
        data = hdul[0].data
        return np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("="))


def _extremes(dtype) -> np.ndarray:
    rng = np.random.default_rng(5)
    if dtype == np.float32:
        values = np.array([0.0, -0.0, -1.5, 3.4e38, -3.4e38, 1e-45, np.inf, -np.inf],
                          np.float32)
        image = rng.normal(10, 50, (31, 47)).astype(np.float32)
        image[0, :values.size] = values
        image[1, :3] = np.frombuffer(np.array([0x7FC00001, 0xFFC12345, 0x7F800001],
                                              np.uint32).tobytes(), np.float32)  # NaN payloads
        return image
    top = np.iinfo(dtype).max
    image = rng.integers(0, top, (31, 47), endpoint=True).astype(dtype)
    image[0, :4] = [0, 1, top - 1, top]
    return image


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_the_plain_reader_gives_astropys_pixels_bit_for_bit(tmp_path, frame_header, dtype):
    path = write_raw_frame(tmp_path / "f.fits", _extremes(dtype), frame_header)
    cards = plain_cards(path)
    assert cards is not None
    fast = plain_image(path, *cards)
    slow = _astropy_image(path)
    assert fast.dtype == slow.dtype and fast.dtype.isnative
    assert fast.shape == slow.shape and fast.flags.c_contiguous
    assert fast.tobytes() == slow.tobytes()


@pytest.mark.parametrize("cards", [{"BSCALE": 2.0}, {"BZERO": 10}, {"BLANK": 0}])
def test_a_scaled_image_is_left_to_astropy(tmp_path, frame_header, cards):
    """BSCALE, BZERO (but the unsigned convention) and BLANK make astropy scale the data."""
    path = tmp_path / "f.fits"
    hdu = fits.PrimaryHDU(np.arange(12, dtype=np.int16).reshape(3, 4),
                          header=frame_header.to_cards())
    hdu.writeto(path)
    with fits.open(path, mode="update") as hdul:
        for key, value in cards.items():
            hdul[0].header[key] = value
    assert plain_image(path, *plain_cards(path)) is None


def test_a_compressed_frame_is_read_by_astropy(tmp_path, frame_header, small_image):
    path = write_raw_frame(tmp_path / "f.fits", small_image, frame_header, compress=True)
    assert plain_cards(path) is None
    back, header = read_raw_frame(path)
    assert np.array_equal(back, small_image) and header == frame_header


def test_the_frame_reader_gives_the_plain_readers_pixels_and_header(tmp_path, frame_header):
    image = _extremes(np.uint16)
    back, header = read_raw_frame(write_raw_frame(tmp_path / "f.fits", image, frame_header))
    assert back.dtype == np.uint16 and np.array_equal(back, image)
    assert header == frame_header
