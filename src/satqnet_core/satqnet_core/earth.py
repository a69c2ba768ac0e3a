"""Earth constants, time, frames and great-circle helpers (MODEL.md section 1).

The Earth is a sphere of mean radius :data:`R_EARTH_M`; station latitudes are
geocentric and the local up direction is the unit position vector. ECI -> ECEF
is a single rotation about z by the Greenwich mean sidereal time (IAU-1982),
with UT1 taken equal to UTC and no nutation or polar motion.

All functions take and return numpy arrays and broadcast over leading axes;
vectors sit on the last axis (``(..., 3)``).
"""

import datetime as _dt
import re

import numpy as np

from .errors import ConfigError

__all__ = [
    "R_EARTH_M",
    "MU_EARTH_M3_S2",
    "OMEGA_EARTH_RAD_S",
    "J2000_JD",
    "parse_utc",
    "julian_date_ut1",
    "gmst_rad",
    "eci_to_ecef",
    "geodetic_to_ecef",
    "ecef_to_geodetic",
    "unit_vectors",
    "enu_basis",
    "elevation_azimuth_range",
    "great_circle_distance_m",
    "initial_bearing_rad",
    "footprint_central_angle_rad",
    "footprint_diameter_m",
]

R_EARTH_M = 6371.0e3  # mean radius, MODEL.md section 1 (paper section 2)
MU_EARTH_M3_S2 = 3.986004418e14  # WGS84 / IERS GM, MODEL.md section 1
OMEGA_EARTH_RAD_S = 7.2921150e-5  # sidereal rotation rate, MODEL.md section 1
J2000_JD = 2451545.0  # Julian date of 2000-01-01T12:00:00 (UT1 here), IAU 1982

_TWO_PI = 2.0 * np.pi
_J2000_UTC = _dt.datetime(2000, 1, 1, 12, 0, 0, tzinfo=_dt.timezone.utc)
_UTC_RE = re.compile(
    r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:?\d{2})?$"
)


def parse_utc(text, key="time.start_utc"):
    """Parse an ISO-8601 UTC instant such as ``"2026-01-01T00:00:00Z"``.

    Parameters
    ----------
    text : str or datetime.datetime
        ISO-8601 date-time. A trailing ``Z`` or an explicit offset is honoured;
        a string without offset is taken as UTC. A ``datetime`` is accepted
        (naive ones are taken as UTC).
    key : str
        Configuration key reported in the error.

    Returns
    -------
    datetime.datetime
        Timezone-aware instant in UTC.

    Raises
    ------
    ConfigError
        If ``text`` is not an ISO-8601 date-time.
    """
    allowed = 'ISO-8601 UTC date-time, e.g. "2026-01-01T00:00:00Z"'
    if isinstance(text, _dt.datetime):
        value = text
    elif isinstance(text, str) and _UTC_RE.match(text.strip()):
        s = text.strip()
        if s.endswith("Z"):
            s = s[:-1] + "+00:00"
        try:
            value = _dt.datetime.fromisoformat(s)
        except ValueError:
            raise ConfigError(key, text, allowed) from None
    else:
        raise ConfigError(key, text, allowed)
    if value.tzinfo is None:
        value = value.replace(tzinfo=_dt.timezone.utc)
    return value.astimezone(_dt.timezone.utc)


def _days_since_j2000(when):
    when = parse_utc(when)
    # timedelta arithmetic keeps microseconds exactly; a float JD near 2.46e6
    # would only resolve ~40 microseconds.
    return (when - _J2000_UTC) / _dt.timedelta(days=1)


def julian_date_ut1(when):
    """Julian date of a UTC instant, with UT1 = UTC (MODEL.md section 1).

    Parameters
    ----------
    when : datetime.datetime or str
        UTC instant (naive datetimes are taken as UTC).

    Returns
    -------
    float
        Julian date in days. Float64 resolves it to about 40 microseconds.
    """
    return J2000_JD + _days_since_j2000(when)


def gmst_rad(when):
    """Greenwich mean sidereal time from the IAU-1982 expression (MODEL.md section 1).

    GMST = 67310.54841 s + (876600 h + 8640184.812866 s) T + 0.093104 s T^2
    - 6.2e-6 s T^3, with T in Julian centuries of UT1 since J2000 (Vallado,
    Fundamentals of Astrodynamics, eq. 3-47). UT1 is taken equal to UTC, so
    the angle carries the |UT1 - UTC| < 0.9 s error (< 7e-5 rad).

    Parameters
    ----------
    when : datetime.datetime or str
        UTC instant.

    Returns
    -------
    float
        GMST in radians, in [0, 2*pi).
    """
    days = _days_since_j2000(when)
    t = days / 36525.0
    # 876600 h * 3600 s/h * T == 86400 s * 36525 * T == 86400 * days exactly;
    # splitting it off as whole days keeps float64 precision.
    frac_day = days - np.floor(days)
    sec = (
        67310.54841
        + 86400.0 * frac_day
        + (8640184.812866 + (0.093104 - 6.2e-6 * t) * t) * t
    )
    theta = np.mod(sec * (_TWO_PI / 86400.0), _TWO_PI)
    return float(theta) if theta < _TWO_PI else 0.0


def _wrap_two_pi(angle_rad):
    out = np.mod(angle_rad, _TWO_PI)
    # np.mod of a tiny negative number rounds to exactly 2*pi.
    return np.where(out >= _TWO_PI, 0.0, out)


def eci_to_ecef(r_eci_m, theta_rad):
    """Rotate ECI vectors into ECEF about z by the Earth angle (MODEL.md section 1).

    Parameters
    ----------
    r_eci_m : array_like, shape (..., 3)
        Inertial position vectors, m.
    theta_rad : float or array_like
        Earth rotation angle theta(t) = GMST(t_start) + omega_E (t - t_start), rad.
        An array is aligned with the *leading* axes of ``r_eci_m``: shape
        ``(n_t,)`` applies per epoch to ``r_eci_m`` of shape ``(n_t, n_sat, 3)``.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ECEF position vectors, m. O(size) time.
    """
    r = np.asarray(r_eci_m, dtype=np.float64)
    theta = np.asarray(theta_rad, dtype=np.float64)
    lead = r.ndim - 1
    if theta.ndim > lead:
        raise ValueError(
            f"theta_rad has {theta.ndim} dims, more than the {lead} leading axes of r_eci_m"
        )
    theta = theta.reshape(theta.shape + (1,) * (lead - theta.ndim))
    c = np.cos(theta)
    s = np.sin(theta)
    out = np.empty(np.broadcast_shapes(r.shape, theta.shape + (3,)), dtype=np.float64)
    x = r[..., 0]
    y = r[..., 1]
    out[..., 0] = c * x + s * y
    out[..., 1] = c * y - s * x
    out[..., 2] = r[..., 2]
    return out


def geodetic_to_ecef(lat_deg, lon_deg, alt_m=0.0):
    """ECEF position of points on the spherical Earth (MODEL.md section 1).

    Parameters
    ----------
    lat_deg, lon_deg : array_like
        Geocentric latitude and longitude, degrees.
    alt_m : array_like, optional
        Height above the sphere of radius R, m.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ECEF position vectors, m.
    """
    lat, lon, alt = np.broadcast_arrays(
        np.asarray(lat_deg, dtype=np.float64),
        np.asarray(lon_deg, dtype=np.float64),
        np.asarray(alt_m, dtype=np.float64),
    )
    return (R_EARTH_M + alt)[..., None] * unit_vectors(lat, lon)


def ecef_to_geodetic(r_m):
    """Geocentric latitude, longitude and height of ECEF points (MODEL.md section 1).

    Parameters
    ----------
    r_m : array_like, shape (..., 3)
        ECEF position vectors, m.

    Returns
    -------
    lat_deg : numpy.ndarray
        Geocentric latitude in [-90, 90], degrees.
    lon_deg : numpy.ndarray
        Longitude in [-180, 180), degrees.
    alt_m : numpy.ndarray
        Height above the sphere of radius R, m.
    """
    r = np.asarray(r_m, dtype=np.float64)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    rho = np.hypot(x, y)
    lat = np.degrees(np.arctan2(z, rho))
    lon = np.degrees(np.arctan2(y, x))
    lon = np.where(lon >= 180.0, lon - 360.0, lon)
    alt = np.hypot(rho, z) - R_EARTH_M
    return lat, lon, alt


def unit_vectors(lat_deg, lon_deg):
    """Unit position (local up) vectors of points on the sphere (MODEL.md section 1).

    Parameters
    ----------
    lat_deg, lon_deg : array_like
        Geocentric latitude and longitude, degrees.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Unit ECEF vectors; ``R_EARTH_M * unit_vectors(lat, lon)`` is the
        station position. See :func:`enu_basis` for east and north too.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    lat, lon = np.broadcast_arrays(lat, lon)
    cl = np.cos(lat)
    return np.stack([cl * np.cos(lon), cl * np.sin(lon), np.sin(lat)], axis=-1)


def enu_basis(lat_deg, lon_deg):
    """Local east, north and up unit vectors in ECEF (MODEL.md section 1).

    Parameters
    ----------
    lat_deg, lon_deg : array_like
        Geocentric latitude and longitude, degrees.

    Returns
    -------
    east, north, up : numpy.ndarray, each shape (..., 3)
        Unit vectors. At a pole, east is the direction of increasing longitude
        at the given ``lon_deg``.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    lat, lon = np.broadcast_arrays(lat, lon)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    east = np.stack([-so, co, np.zeros_like(so)], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return east, north, up


def elevation_azimuth_range(station_ecef_m, target_ecef_m):
    """Elevation, azimuth and slant range of targets seen from stations (MODEL.md section 5).

    The topocentric frame is ENU at the station with up = unit position
    vector (spherical Earth, MODEL.md section 1).

    Parameters
    ----------
    station_ecef_m : array_like, shape (..., 3)
        Station ECEF positions, m (need not lie on the sphere).
    target_ecef_m : array_like, shape (..., 3)
        Target ECEF positions, m; broadcast against the stations.

    Returns
    -------
    elev_rad : numpy.ndarray
        Elevation above the local horizontal in [-pi/2, pi/2], rad
        (zenith angle = pi/2 - elevation).
    az_rad : numpy.ndarray
        Azimuth clockwise from north in [0, 2*pi), rad.
    range_m : numpy.ndarray
        Slant range |r_target - r_station|, m.
    """
    g = np.asarray(station_ecef_m, dtype=np.float64)
    s = np.asarray(target_ecef_m, dtype=np.float64)
    lon = np.arctan2(g[..., 1], g[..., 0])
    lat = np.arctan2(g[..., 2], np.hypot(g[..., 0], g[..., 1]))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    d = s - g
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    e = -so * dx + co * dy
    n = -sl * co * dx - sl * so * dy + cl * dz
    u = cl * co * dx + cl * so * dy + sl * dz
    horiz = np.hypot(e, n)
    elev = np.arctan2(u, horiz)
    az = _wrap_two_pi(np.arctan2(e, n))
    rng = np.sqrt(horiz * horiz + u * u)
    return elev, az, rng


def great_circle_distance_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Great-circle distance on the sphere of radius R (MODEL.md sections 3-4).

    Parameters
    ----------
    lat1_deg, lon1_deg, lat2_deg, lon2_deg : array_like
        Geocentric coordinates of the two points, degrees; broadcast.

    Returns
    -------
    numpy.ndarray
        Distance along the surface, m. Uses the atan2 (Vincenty, sphere)
        form, which equals the haversine and stays accurate both for nearby
        points and near antipodes, where asin/acos forms lose digits.
    """
    p1 = np.radians(np.asarray(lat1_deg, dtype=np.float64))
    p2 = np.radians(np.asarray(lat2_deg, dtype=np.float64))
    dl = np.radians(np.asarray(lon2_deg, dtype=np.float64) - np.asarray(lon1_deg, dtype=np.float64))
    s1, c1 = np.sin(p1), np.cos(p1)
    s2, c2 = np.sin(p2), np.cos(p2)
    cdl = np.cos(dl)
    y = np.hypot(c2 * np.sin(dl), c1 * s2 - s1 * c2 * cdl)
    x = s1 * s2 + c1 * c2 * cdl
    return R_EARTH_M * np.arctan2(y, x)


def initial_bearing_rad(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Initial great-circle bearing from point 1 to point 2 (MODEL.md section 6 ring order).

    Parameters
    ----------
    lat1_deg, lon1_deg, lat2_deg, lon2_deg : array_like
        Geocentric coordinates, degrees; broadcast.

    Returns
    -------
    numpy.ndarray
        Bearing clockwise from north in [0, 2*pi), rad (0 for coincident points).
    """
    p1 = np.radians(np.asarray(lat1_deg, dtype=np.float64))
    p2 = np.radians(np.asarray(lat2_deg, dtype=np.float64))
    dl = np.radians(np.asarray(lon2_deg, dtype=np.float64) - np.asarray(lon1_deg, dtype=np.float64))
    y = np.sin(dl) * np.cos(p2)
    x = np.cos(p1) * np.sin(p2) - np.sin(p1) * np.cos(p2) * np.cos(dl)
    return _wrap_two_pi(np.arctan2(y, x))


def footprint_central_angle_rad(altitude_m, max_zenith_rad):
    """Earth central half-angle of the cap where a satellite has zenith <= z_max (MODEL.md section 5).

    In the triangle Earth centre O, station G, satellite S the angle at G is
    pi - z, so the sine rule gives sin(angle at S) = R sin(z) / (R + h) and the
    central angle is lambda = z - asin(R sin z / (R + h)).

    Parameters
    ----------
    altitude_m : array_like
        Satellite altitude above the sphere, m (> 0).
    max_zenith_rad : array_like
        Zenith cutoff z_max in [0, pi/2], rad.

    Returns
    -------
    numpy.ndarray
        Central half-angle lambda, rad.
    """
    h = np.asarray(altitude_m, dtype=np.float64)
    z = np.asarray(max_zenith_rad, dtype=np.float64)
    nadir = np.arcsin(R_EARTH_M * np.sin(z) / (R_EARTH_M + h))
    return z - nadir


def footprint_diameter_m(altitude_m, max_zenith_rad):
    """Footprint diameter 2 R lambda along the surface (MODEL.md section 5; paper D_fp).

    Parameters
    ----------
    altitude_m : array_like
        Satellite altitude above the sphere, m.
    max_zenith_rad : array_like
        Zenith cutoff, rad.

    Returns
    -------
    numpy.ndarray
        Great-circle diameter of the visibility cap, m.
    """
    return 2.0 * R_EARTH_M * footprint_central_angle_rad(altitude_m, max_zenith_rad)
