"""A ``calibrations`` row (or a ``truth_frames`` row) as the camera it describes: its rotation
R (``r11`` .. ``r33``), focal length and principal point, with the image size of the station's
camera. The triangulation and the predictions both place pixels through it."""

from __future__ import annotations

import numpy as np

from geometry import Camera

__all__ = ["camera_from_row"]


def camera_from_row(row, width: int, height: int) -> Camera:
    """A Camera from a ``calibrations`` (or ``truth_frames``) row."""
    R = np.array([[row[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)], float)
    return Camera(R, float(row["focal_px"]), width, height, float(row["xc_px"]),
                  float(row["yc_px"]))
