"""Two-line element sets, SGP4 propagation (TEME) and ITRS positions for range predictions.

The paper predicts ranges with planetarium software (Sec. 7, Table 2); here SGP4 (the
``sgp4`` package, vectorised with ``SatrecArray``) gives TEME states, rotated to ITRS by
astropy's TEME -> ITRS transform, evaluated once per time for all satellites.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import astropy.units as u
import numpy as np
from astropy.coordinates import ITRS, TEME, CartesianRepresentation
from astropy.time import Time
from sgp4.api import Satrec, SatrecArray

__all__ = [
    "Propagation",
    "Tle",
    "TleError",
    "TleWarning",
    "apparent_direction_itrs",
    "light_time_s",
    "parse_tles",
    "propagate_itrs",
    "propagate_teme",
    "read_tles",
    "teme_to_itrs_matrices",
    "tle_checksum",
    "topocentric_range_km",
]

C_KM_S = 299_792.458
EARTH_ROTATION_RAD_S = 7.292115e-5  # IERS conventions nominal rate, for first-order terms


class TleError(ValueError):
    """A malformed element set (message names the file and line)."""


class TleWarning(UserWarning):
    """A malformed element set skipped in non-strict reading."""


def tle_checksum(line: str) -> int:
    """Modulo-10 checksum of columns 1-68: digits count their value, '-' counts 1."""
    return sum(int(ch) if ch.isdigit() else (1 if ch == "-" else 0) for ch in line[:68]) % 10


@dataclass(frozen=True)
class Tle:
    """One element set. ``line1``/``line2`` are the 69-column lines; ``name`` may be ""."""

    name: str
    line1: str
    line2: str
    satnum: int

    def satrec(self) -> Satrec:
        """A fresh ``sgp4`` ``Satrec`` (WGS72 constants, as the elements are fitted)."""
        return Satrec.twoline2rv(self.line1, self.line2)

    @property
    def epoch(self) -> Time:
        """Element-set epoch (UTC)."""
        s = self.satrec()
        return Time(s.jdsatepoch, s.jdsatepochF, format="jd", scale="utc")


def _check_set(name, l1, l2, where1, where2):
    """Validate a line pair; returns a Tle or raises TleError."""
    for line, num, where in ((l1, "1", where1), (l2, "2", where2)):
        if len(line) < 69:
            raise TleError(f"{where}: line {num} has {len(line)} columns, expected 69")
        if line[0] != num or line[1] != " ":
            raise TleError(f"{where}: expected line {num} of an element set")
        want = tle_checksum(line)
        if not line[68].isdigit() or int(line[68]) != want:
            raise TleError(f"{where}: checksum {line[68]!r} != computed {want}")
    if l1[2:7] != l2[2:7]:
        raise TleError(f"{where2}: catalog number {l2[2:7]!r} differs from line 1 ({l1[2:7]!r})")
    try:
        sat = Satrec.twoline2rv(l1[:69], l2[:69])
    except Exception as exc:  # sgp4 raises ValueError on unparsable fields
        raise TleError(f"{where1}: cannot parse element set: {exc}") from exc
    return Tle(name=name, line1=l1[:69], line2=l2[:69], satnum=int(sat.satnum))


def parse_tles(lines, *, source="<string>", strict=True, errors=None) -> list[Tle]:
    """Parse element sets from text lines (3-line "name + 2 lines" or bare 2-line format).

    Blank lines and lines starting with '#' are ignored; a name line may carry the "0 "
    prefix of the 3LE format; columns after 69 are ignored. ``strict`` raises
    :class:`TleError` on the first bad set (message: ``source:lineno: ...``); otherwise bad
    sets are skipped and reported, appended to ``errors`` if a list is given, else as
    :class:`TleWarning` warnings.
    """
    if isinstance(lines, str):
        lines = lines.splitlines()
    rows = [(i, ln.rstrip("\r\n").rstrip()) for i, ln in enumerate(lines, start=1)]
    rows = [(i, ln) for i, ln in rows if ln.strip() and not ln.lstrip().startswith("#")]
    out: list[Tle] = []
    k = 0
    name = ""

    def report(err):
        if strict:
            raise err
        if errors is not None:
            errors.append(err)
        else:
            warnings.warn(str(err), TleWarning, stacklevel=3)

    while k < len(rows):
        i, ln = rows[k]
        if ln.startswith("1 "):
            if k + 1 >= len(rows) or not rows[k + 1][1].startswith("2 "):
                report(TleError(f"{source}:{i}: line 1 without a following line 2"))
                k += 1
                name = ""
                continue
            j, ln2 = rows[k + 1]
            try:
                out.append(_check_set(name, ln, ln2, f"{source}:{i}", f"{source}:{j}"))
            except TleError as err:
                report(err)
            k += 2
            name = ""
            continue
        if ln.startswith("2 "):
            report(TleError(f"{source}:{i}: line 2 without a preceding line 1"))
            k += 1
            name = ""
            continue
        if name:
            report(TleError(f"{source}:{i}: two name lines in a row (previous: {name!r})"))
        name = ln[2:].strip() if ln.startswith("0 ") else ln.strip()
        k += 1
    if name:
        report(TleError(f"{source}: trailing name line {name!r} without elements"))
    return out


def read_tles(path, *, strict=True, errors=None) -> list[Tle]:
    """Read a TLE file (see :func:`parse_tles`); errors name the file and line number."""
    path = Path(path)
    text = path.read_text(encoding="ascii", errors="replace")
    return parse_tles(text.splitlines(), source=str(path), strict=strict, errors=errors)


class Propagation(NamedTuple):
    """SGP4 states for satellites x times."""

    position_km: np.ndarray  # (n_sat, n_time, 3)
    velocity_km_s: np.ndarray  # (n_sat, n_time, 3)
    error: np.ndarray  # (n_sat, n_time) sgp4 error codes, 0 = ok (NaN states otherwise)


def _as_tle_list(tles):
    if isinstance(tles, (Tle, Satrec)):
        return [tles]
    return list(tles)


def _times_1d(times) -> Time:
    t = times if isinstance(times, Time) else Time(times, scale="utc")
    return t.reshape(-1) if t.shape else t.reshape((1,))


def propagate_teme(tles, times) -> Propagation:
    """SGP4 TEME states of ``tles`` (Tle, Satrec or a sequence of them) at ``times``.

    ``times`` is an astropy ``Time`` (scalar or 1-D; n_time = 1 for a scalar). The
    element-set epochs are UTC, so the times are passed to SGP4 as UTC Julian dates. Errors
    do not raise: ``error`` holds sgp4's codes and the states are NaN there.
    """
    sats = [t.satrec() if isinstance(t, Tle) else t for t in _as_tle_list(tles)]
    t = _times_1d(times).utc
    if not sats:
        empty = np.empty((0, len(t), 3))
        return Propagation(empty, empty.copy(), np.empty((0, len(t)), dtype=np.uint8))
    e, r, v = SatrecArray(sats).sgp4(np.asarray(t.jd1, float), np.asarray(t.jd2, float))
    r = np.asarray(r, float)
    v = np.asarray(v, float)
    bad = e != 0
    r[bad] = np.nan
    v[bad] = np.nan
    return Propagation(r, v, np.asarray(e))


def _teme_to_itrs_rot(t: Time) -> np.ndarray:
    """(n_time, 3, 3) rotation matrices TEME -> ITRS, by transforming basis vectors."""
    n = len(t)
    basis = np.broadcast_to(np.eye(3), (n, 3, 3))  # [time, basis vector j, component i]
    rep = CartesianRepresentation(np.moveaxis(basis, -1, 0) * u.km, copy=False)
    teme = TEME(rep, obstime=t[:, None])
    out = teme.transform_to(ITRS(obstime=t[:, None])).cartesian.xyz.to_value(u.km)
    return np.moveaxis(out, 0, -2)  # M[t, i, j] = component i of transformed e_j


def teme_to_itrs_matrices(times, *, with_rate=False):
    """Rotation matrices TEME -> ITRS per time, (n_time, 3, 3) (astropy's transform).

    With ``with_rate`` also their time derivative (1/s, central difference over 1 s as
    astropy's finite-difference velocity transform), for velocities:
    ``v_itrs = M v_teme + dM/dt r_teme``.
    """
    t = _times_1d(times)
    if not with_rate:
        return _teme_to_itrs_rot(t)
    half = 0.5  # s
    shifted = t[None, :] + np.array([-half, 0.0, half])[:, None] * u.s
    lo, mid, hi = np.split(_teme_to_itrs_rot(shifted.reshape(-1)), 3)
    return mid, (hi - lo) / (2.0 * half)


def propagate_itrs(tles, times) -> Propagation:
    """SGP4 states in ITRS (ECEF) km and km/s, shapes as :func:`propagate_teme`.

    The TEME -> ITRS rotation (astropy: GMST82 + polar motion) is computed once per time
    and applied to all satellites, so 15,000 satellites at one time take well under a second.
    Velocities include the Earth-rotation term.
    """
    t = _times_1d(times)
    teme = propagate_teme(tles, t)
    M, Mdot = teme_to_itrs_matrices(t, with_rate=True)
    r = np.einsum("tij,stj->sti", M, teme.position_km)
    v = np.einsum("tij,stj->sti", M, teme.velocity_km_s) + np.einsum(
        "tij,stj->sti", Mdot, teme.position_km
    )
    return Propagation(r, v, teme.error)


def topocentric_range_km(pos_km, station_km):
    """Distance (km) from ``station_km`` (..., 3) to ``pos_km`` (..., 3), broadcast."""
    return np.linalg.norm(np.asarray(pos_km, float) - np.asarray(station_km, float), axis=-1)


def light_time_s(pos_km, station_km):
    """One-way light time (s) from the object to the station (~0.07 s at 20,000 km).

    A satellite imaged at t_mid was where it is seen at ``t_mid - light_time_s``.
    """
    return topocentric_range_km(pos_km, station_km) / C_KM_S


def apparent_direction_itrs(pos_km, vel_km_s, station_km):
    """Apparent topocentric direction (unit, ITRS axes) of an Earth-orbiting object.

    ``pos_km``/``vel_km_s`` are its ITRS state at the reception time t (as from
    :func:`propagate_itrs`), ``station_km`` the observer. To first order in the light time
    tau = |X - O| / c (the neglected terms are ~1e-11 rad for MEO),

        u ~ (X - O) - tau * [V + omega x (X - O)],

    where ``-tau V`` is the light-time correction and ``-tau omega x (X - O)`` combines the
    Earth's rotation during tau with the observer's diurnal aberration (in a geocentric
    inertial frame: the inertial light-time position seen by the moving observer). The
    second term is ~1 arcsec at 20,000 km and ~2 arcsec at 40,000 km, and is perpendicular
    to the line of sight (ranges are unaffected). There is no annual aberration: the object
    shares the Earth's orbital motion. A camera rotation calibrated on the stars' apparent
    places maps pixels to these directions.
    """
    X = np.asarray(pos_km, float)
    V = np.asarray(vel_km_s, float)
    L = X - np.asarray(station_km, float)
    tau = np.linalg.norm(L, axis=-1, keepdims=True) / C_KM_S
    omega = np.array([0.0, 0.0, EARTH_ROTATION_RAD_S])
    app = L - tau * (V + np.cross(omega, L))
    return app / np.linalg.norm(app, axis=-1, keepdims=True)
