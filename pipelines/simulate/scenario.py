"""Scenarios: what a simulated night contains (stations, cameras, passes, image defects).

Scenario ``paper`` replays the night of the paper (Sec. 7, Table 2): the Feleacu and Marisel
stations and six passes, with their windows (converted from UTC+3 to UTC) and field centres.
Scenario ``small`` is one GPS-like pass of at most 20 pairs on half-size frames, for fast tests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from geometry import dms_to_deg

__all__ = ["PassSpec", "StationSim", "Scenario", "SCENARIOS", "get_scenario", "PAPER_PASSES"]


@dataclass(frozen=True)
class PassSpec:
    """One predicted apparition: an object crossing a sky region during a window.

    ``mid_ra_deg``/``mid_dec_deg`` is where the object is, seen from the left station, at the
    middle of the window (for synthetic element sets the orbit is built to pass there);
    ``range_km`` the range there and ``orbit_class`` the kind of orbit to build.
    ``catalog_name`` names the object in a real element-set file (``--tle``).
    """

    region: str
    name: str
    catalog_name: str
    start_utc: str
    end_utc: str
    mid_ra_deg: float
    mid_dec_deg: float
    range_km: float
    orbit_class: str  # "MEO-GLONASS", "MEO-GPS", "HEO-MOLNIYA", "GEO"
    brightness_dnu: float = 40.0
    flicker: bool = False


@dataclass(frozen=True)
class StationSim:
    id: str
    side: str
    lat_deg: float
    lon_deg: float
    height_m: float
    focal_px: float
    instrume: str = "Canon EOS 50D"
    telescop: str = "Celestron C6-NGT"
    clock_offset_s: float = 0.0
    mirrored: bool = False


# The paper's stations (Sec. 7).
FELEACU = StationSim("feleacu", "left", float(dms_to_deg(46, 42, 36.50)),
                     float(dms_to_deg(23, 35, 36.74)), 743.0, 79772.22)
MARISEL = StationSim("marisel", "right", float(dms_to_deg(46, 40, 34.362)),
                     float(dms_to_deg(23, 7, 8.904)), 1130.0, 79839.60)

# The paper's six passes (Table 2; UTC = the table's UTC+3 minus 3 h). Brightnesses from
# Fig. 14 (55, 65, 30, 22, 15 DNU); Molniya 1-91 flickers (Fig. 15).
PAPER_PASSES: tuple[PassSpec, ...] = (
    PassSpec("SAO37985", "GLONASS 733", "COSMOS 2457 (GLONASS)", "2012-10-22T21:33:24",
             "2012-10-22T21:35:16", 35.55, 45.96, 19223.60, "MEO-GLONASS", 55.0),
    PassSpec("SAO37985", "GLONASS 738", "COSMOS 2466 (GLONASS)", "2012-10-22T21:35:40",
             "2012-10-22T21:37:24", 35.44, 45.92, 19242.26, "MEO-GLONASS", 65.0),
    PassSpec("SAO54449", "GPS PRN 10", "NAVSTAR 38 (USA 126)", "2012-10-22T22:21:32",
             "2012-10-22T22:23:56", 16.91, 30.50, 20455.47, "MEO-GPS", 30.0),
    PassSpec("SAO54449", "GPS PRN 8", "NAVSTAR 44 (USA 135)", "2012-10-22T22:47:48",
             "2012-10-22T22:49:40", 16.65, 30.55, 20860.97, "MEO-GPS", 22.0),
    PassSpec("SAO36361", "Molniya 3-41", "MOLNIYA 3-41", "2012-10-22T23:09:16",
             "2012-10-22T23:16:04", 6.82, 44.24, 32054.90, "HEO-MOLNIYA", 18.0),
    PassSpec("SAO25214", "Molniya 1-91", "MOLNIYA 1-91", "2012-10-22T23:37:40",
             "2012-10-22T23:50:44", 82.83, 57.92, 39828.90, "HEO-MOLNIYA", 40.0, True),
)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a simulated night except the seed.

    Image defects and pointing errors are drawn from the seed; their sizes are set here.
    """

    name: str
    night: str
    description: str
    stations: tuple[StationSim, ...]
    passes: tuple[PassSpec, ...]
    width_px: int = 2352
    height_px: int = 1568
    focal_scale: float = 1.0  # multiplies the stations' focal lengths (binned sensors)
    exptime_s: float = 5.0
    cadence_s: float = 8.0
    margin_s: float = 16.0  # frames taken before and after each window
    max_pairs: int | None = None
    # (start, end) UTC: frames all night long at the cadence instead of in the passes' windows,
    # each in the region of the pass nearest in time (a camera going from field to field
    # through the night, frames without satellites included), e.g. the bench's 3-hour night
    span_utc: tuple[str, str] | None = None
    # sky and sensor
    background_dnu: float = 5.0
    read_noise_dnu: float = 1.0
    gain_dnu_per_e: float = 1.0
    flux_mag12_dnu: float = 1500.0  # total signal of a magnitude-12 star
    image_mag_limit: float = 14.0
    catalog_mag_limit: float = 12.0
    brightest_mag: float = 6.0
    density_mag12_per_deg2: float = 25.0  # stars brighter than mag 12 per square degree
    density_slope: float = 0.42  # log10 N(<m) per magnitude (x2.6 per magnitude)
    seeing_fwhm_px: float = 3.4
    seeing_jitter: float = 0.08  # relative frame-to-frame variation of the seeing
    saturation_dnu: int = 255
    hot_pixels: int = 150
    cosmic_rays_per_frame: float = 3.0
    gradient_dnu: float = 0.0
    jpeg_quality: int | None = None
    spikes: bool = True
    cloud_fraction: float = 0.0
    # pointing (a star-tracking equatorial mount)
    offset_px_max: float = 250.0
    jitter_px: float = 6.0
    jump_probability: float = 0.05
    jump_px: float = 40.0
    drift_px_per_min: float = 2.0
    roll_deg: tuple[float | None, ...] = (None, None)  # None: drawn from the seed
    # satellites
    streak_substeps_per_px: float = 2.0
    flicker_period_frames: float = 7.0

    def with_(self, **changes) -> Scenario:
        """A copy with some fields changed (e.g. ``cloud_fraction``, ``jpeg_quality``)."""
        return dataclasses.replace(self, **changes)

    @property
    def regions(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(p.region for p in self.passes))


_SMALL_PASS = PassSpec("SAO54449", "GPS TEST", "NAVSTAR 38 (USA 126)", "2012-10-22T22:22:10",
                       "2012-10-22T22:23:18", 16.91, 30.50, 20455.47, "MEO-GPS", 35.0)

SCENARIOS: dict[str, Scenario] = {
    "paper": Scenario(
        name="paper", night="2012-10-22",
        description="the paper's night: Feleacu-Marisel, four regions, six passes (Table 2)",
        stations=(FELEACU, MARISEL), passes=PAPER_PASSES),
    "small": Scenario(
        name="small", night="2012-10-22",
        description="one GPS pass, at most 20 pairs, half-size (2x2 binned) frames",
        stations=(FELEACU, MARISEL), passes=(_SMALL_PASS,), width_px=1176, height_px=784,
        focal_scale=0.5, margin_s=8.0, max_pairs=12, hot_pixels=40, flux_mag12_dnu=1500.0,
        seeing_fwhm_px=2.6, offset_px_max=120.0, jitter_px=3.0, jump_px=20.0),
    "night3h": Scenario(
        name="night3h", night="2012-10-22",
        description="the paper's night observed for 3 hours at its 8 s cadence (1,350 pairs; "
                    "the six passes of Table 2, each field kept until the next pass nears)",
        stations=(FELEACU, MARISEL), passes=PAPER_PASSES,
        span_utc=("2012-10-22T21:05:00", "2012-10-23T00:05:00")),
}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}") \
            from None

