"""The background of eq. 15: the other frame warped onto this one, and smoothed.

    I_B = I_RL * G                                                           (15)

:func:`warp_to` resamples the other station's frame onto the foreground's pixels by the star
transform (bilinear; the no-data value where it has no counterpart), :func:`gaussian_background`
smooths it; :func:`warp_window` bounds the part of the frame the other one covers, so that the
smoothing can leave the rest, all no-data, alone.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["kernel_radius", "warp_to", "no_data_value", "warp_window", "outline_window",
           "gaussian_background", "smoothed_warp"]


def kernel_radius(sigma_px: float, dtype=np.uint8) -> int:
    """Half size of the Gaussian kernel OpenCV uses for ``sigma_px`` (``ksize=(0, 0)``)."""
    k = int(round(sigma_px * (3 if np.dtype(dtype) == np.uint8 else 4) * 2 + 1)) | 1
    return k // 2


def warp_to(other: np.ndarray, matrix: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``other`` resampled onto the foreground's pixel grid: ``out(p) = other(matrix @ p)``.

    ``matrix`` (2x3) maps foreground pixels to ``other``'s pixels (for the left side, the
    left->right star transform); bilinear, sub-pixel. Outside ``other`` it is
    :func:`no_data_value` (the full scale, or +inf for floats): there the difference of eq. 20
    is never positive and the background star mask is set, so those pixels, and the smoothing
    kernel's margin about them, cannot become candidates (see also :class:`AffineRegion`).
    """
    h, w = shape
    return cv2.warpAffine(other, np.asarray(matrix, np.float64), (int(w), int(h)),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=no_data_value(other))


def no_data_value(image: np.ndarray) -> float:
    """The background value where there is no warped counterpart."""
    if np.issubdtype(image.dtype, np.integer):
        return float(np.iinfo(image.dtype).max)
    return float("inf")


def warp_window(matrix: np.ndarray, other_shape: tuple[int, int],
                shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """Rows ``y0:y1`` and columns ``x0:x1`` of the foreground outside which :func:`warp_to`
    is everywhere :func:`no_data_value`: the other image's outline mapped back, with a pixel
    of margin beyond the bilinear reach (the fields of two stations overlap partly)."""
    m = np.asarray(matrix, np.float64)
    ho, wo = other_shape
    return outline_window(m[:, :2], m[:, 2], (-2.0, wo + 1.0), (-2.0, ho + 1.0), shape)


def outline_window(a: np.ndarray, t: np.ndarray, xr: tuple[float, float],
                   yr: tuple[float, float], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """Rows and columns (y0, y1, x0, x1) of ``shape`` holding every pixel p with ``a p + t``
    in the rectangle ``xr`` x ``yr`` (another image's pixels), a pixel of margin more (in
    plain floats: numpy's 2 x 2 inverse would cost more than the rest)."""
    (a11, a12), (a21, a22) = a.tolist()
    det = a11 * a22 - a12 * a21
    tx, ty = float(t[0]), float(t[1])
    px, py = [], []
    for qx in xr:
        for qy in yr:
            ux, uy = qx - tx, qy - ty
            px.append((a22 * ux - a12 * uy) / det)
            py.append((a11 * uy - a21 * ux) / det)
    h, w = shape
    x0, x1 = min(max(math.floor(min(px)) - 1, 0), w), min(max(math.ceil(max(px)) + 2, 0), w)
    y0, y1 = min(max(math.floor(min(py)) - 1, 0), h), min(max(math.ceil(max(py)) + 2, 0), h)
    return y0, max(y1, y0), x0, max(x1, x0)


def gaussian_background(warped: np.ndarray, sigma_px: float,
                        within: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """I_B = I_warped * G (eq. 15), same type as the input.

    ``within`` (:func:`warp_window`): rows and columns outside which an 8-bit ``warped`` is
    everywhere its no-data value. Only they and the kernel's reach about them are blurred
    (the blur of a constant is that constant, bit for bit, in OpenCV's fixed-point 8-bit
    filter), the same image a third faster where the fields overlap by two thirds.
    """
    if sigma_px <= 0:
        return warped
    if within is None or warped.dtype != np.uint8:
        return cv2.GaussianBlur(warped, (0, 0), float(sigma_px), borderType=cv2.BORDER_REFLECT)
    out = np.full_like(warped, no_data_value(warped))
    _blur_within(warped, float(sigma_px), within, out)
    return out


def smoothed_warp(other: np.ndarray, matrix: np.ndarray, shape: tuple[int, int],
                  sigma_px: float) -> np.ndarray:
    """I_B of eq. 15 from the other frame: :func:`gaussian_background` of :func:`warp_to`
    within :func:`warp_window`, the blur written over the warp (an 8-bit frame: one
    full-size image made, not two)."""
    warped = warp_to(other, matrix, shape)
    if sigma_px <= 0 or warped.dtype != np.uint8:
        return gaussian_background(warped, sigma_px)
    _blur_within(warped, float(sigma_px), warp_window(matrix, other.shape, shape), warped)
    return warped


def _blur_within(image: np.ndarray, sigma_px: float, within: tuple[int, int, int, int],
                 out: np.ndarray) -> None:
    """The blur of ``image`` over ``within`` and the kernel's reach about it, into ``out``
    (which may be ``image``; elsewhere it must hold the no-data value)."""
    k = kernel_radius(sigma_px, image.dtype)
    h, w = image.shape
    y0, y1, x0, x1 = within
    out_y, out_x = (max(y0 - k, 0), min(y1 + k, h)), (max(x0 - k, 0), min(x1 + k, w))
    in_y, in_x = (max(y0 - 2 * k, 0), min(y1 + 2 * k, h)), (max(x0 - 2 * k, 0), min(x1 + 2 * k, w))
    if out_y[1] <= out_y[0] or out_x[1] <= out_x[0]:
        return
    # the window's edges inside the frame lie a kernel beyond the pixels kept: the border
    # rule touches only the frame's own edges, as when blurring all of it
    part = cv2.GaussianBlur(image[in_y[0]:in_y[1], in_x[0]:in_x[1]], (0, 0), sigma_px,
                            borderType=cv2.BORDER_REFLECT)
    out[out_y[0]:out_y[1], out_x[0]:out_x[1]] = part[out_y[0] - in_y[0]:out_y[1] - in_y[0],
                                                     out_x[0] - in_x[0]:out_x[1] - in_x[0]]
