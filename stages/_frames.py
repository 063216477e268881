"""A raw frame as every pixel-reading stage sees it (calibrate, difference, rematch).

One place decides what a frame's pixels mean (:func:`geometry.sensor.sensor_view`: the black
level off, saturation, a Bayer mosaic read as luminance) and which region it belongs to
(:meth:`schemas.NightManifest.region_of`: REGION, else the region ingest scheduled for it), so
that the stages cannot disagree.
"""

from __future__ import annotations

import dataclasses

from geometry.sensor import SensorView, sensor_levels, sensor_view
from schemas import ContractError, FrameError

__all__ = ["read_view", "read_frame", "with_region", "camera_of"]


def camera_of(io, station: str):
    """The station's camera of night.toml, or None (no manifest input, unknown station)."""
    try:
        manifest = io.manifest
    except ContractError:
        return None
    return next((s.camera for s in manifest.stations if s.id == station), None)


def with_region(io, header):
    """The header with its region: REGION, else the one night.toml's schedule gives it."""
    if header.region is not None:
        return header
    try:
        region = io.manifest.region_of(header)
    except ContractError:
        return header
    return header if region is None else dataclasses.replace(header, region=region)


def read_view(io, ref) -> tuple[SensorView, object]:
    """(the sensor view, the header with its region) of a raw frame; FrameError as io.read."""
    image, header = io.read(ref)
    black, saturation, mosaic = sensor_levels(header, camera_of(io, header.station))
    view = sensor_view(image, black_adu=black, saturation_adu=saturation, mosaic=mosaic)
    return view, with_region(io, header)


def read_frame(io, station: str, frame: str, connection: str = "frames"):
    """(sensor view, None) or (None, why) for a raw frame read through a stage's ``io``: the
    frame minus its black level, a mosaic as luminance (:func:`read_view`)."""
    refs = io.refs(connection, station=station, frame=frame)
    if not refs:
        return None, f"raw frame {station}/{frame} not in the archive"
    try:
        view, _ = read_view(io, refs[0])
    except FrameError as exc:
        return None, str(exc)
    return view, None
