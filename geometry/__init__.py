"""skyrange geometry core: time, geodesy, sky directions, camera model, stereo.

Pure, vectorised functions over numpy arrays (scalars accepted). Angles are radians in code
unless a name says ``_deg``; positions are km in ITRS (= ECEF, WGS84 geodesy); times are
astropy ``Time`` in UTC. See DESIGN.md, "Conventions". This package imports nothing else of
the project. Importing it configures astropy for offline use (:mod:`geometry._iers`).
"""

from geometry._iers import configure_offline

configure_offline()

from geometry.camera import (  # noqa: E402
    Camera,
    camera_rays,
    earth_rotation,
    pinhole_pixels,
    quaternion_to_rotation,
    rotation_angle_between,
    rotation_from_radec,
    rotation_from_vector,
    rotation_look_at,
    rotation_to_quaternion,
    star_tracking_rotation,
)
from geometry.epipolar import (  # noqa: E402
    EpipolarSegment,
    epipolar_line_from_fundamental,
    epipolar_segment,
    fundamental_matrix,
    line_intersection,
    point_line_distance,
)
from geometry.orbit_classes import orbit_class  # noqa: E402
from geometry.orbits import (  # noqa: E402
    Propagation,
    Tle,
    TleError,
    TleWarning,
    apparent_direction_itrs,
    light_time_s,
    parse_tles,
    propagate_itrs,
    propagate_teme,
    read_tles,
    teme_to_itrs_matrices,
    topocentric_range_km,
)
from geometry.sky import (  # noqa: E402
    angular_separation,
    itrs_to_radec_deg,
    radec_to_unit,
    star_unit_vectors_itrs,
    unit_to_radec,
)
from geometry.stations import (  # noqa: E402
    Station,
    dms_to_deg,
    enu_basis_itrs,
    geodetic_to_itrs_km,
)
from geometry.timeutil import mid_exposure, to_time  # noqa: E402
from geometry.transforms2d import RigidTransform, SimilarityTransform  # noqa: E402
from geometry.triangulate import (  # noqa: E402
    ClosestApproach,
    Triangulation,
    closest_approach,
    position_covariance_km2,
    range_sigma_km,
    triangulate,
)

__all__ = [
    "Camera",
    "camera_rays",
    "pinhole_pixels",
    "rotation_from_vector",
    "earth_rotation",
    "star_tracking_rotation",
    "ClosestApproach",
    "EpipolarSegment",
    "Propagation",
    "RigidTransform",
    "SimilarityTransform",
    "Station",
    "Tle",
    "TleError",
    "TleWarning",
    "Triangulation",
    "angular_separation",
    "apparent_direction_itrs",
    "closest_approach",
    "configure_offline",
    "dms_to_deg",
    "enu_basis_itrs",
    "epipolar_line_from_fundamental",
    "epipolar_segment",
    "fundamental_matrix",
    "geodetic_to_itrs_km",
    "itrs_to_radec_deg",
    "light_time_s",
    "line_intersection",
    "mid_exposure",
    "orbit_class",
    "parse_tles",
    "point_line_distance",
    "position_covariance_km2",
    "propagate_itrs",
    "propagate_teme",
    "quaternion_to_rotation",
    "radec_to_unit",
    "range_sigma_km",
    "read_tles",
    "rotation_angle_between",
    "rotation_from_radec",
    "rotation_look_at",
    "rotation_to_quaternion",
    "star_unit_vectors_itrs",
    "teme_to_itrs_matrices",
    "to_time",
    "topocentric_range_km",
    "triangulate",
    "unit_to_radec",
]
