"""Tests of satqnet_core.earth: time, frames, great circles, footprint (MODEL.md section 1)."""

import datetime as dt
import math

import numpy as np
import pymap3d
import pytest
from skyfield.api import load

from satqnet_core import earth
from satqnet_core.earth import (
    OMEGA_EARTH_RAD_S,
    R_EARTH_M,
    ecef_to_geodetic,
    eci_to_ecef,
    elevation_azimuth_range,
    enu_basis,
    footprint_central_angle_rad,
    footprint_diameter_m,
    geodetic_to_ecef,
    gmst_rad,
    great_circle_distance_m,
    initial_bearing_rad,
    julian_date_ut1,
    parse_utc,
    unit_vectors,
)
from satqnet_core.errors import ConfigError

UTC = dt.timezone.utc
SPHERE = pymap3d.Ellipsoid(R_EARTH_M, R_EARTH_M)  # geodetic == geocentric on it


def _wrap_pi(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def test_constants_match_model():
    assert R_EARTH_M == 6371.0e3
    assert earth.MU_EARTH_M3_S2 == 3.986004418e14
    assert OMEGA_EARTH_RAD_S == 7.2921150e-5


def test_parse_utc_variants():
    ref = dt.datetime(2026, 1, 1, tzinfo=UTC)
    assert parse_utc("2026-01-01T00:00:00Z") == ref
    assert parse_utc("2026-01-01T00:00:00Z").tzinfo is not None
    assert parse_utc("2026-01-01T00:00:00") == ref
    assert parse_utc("2026-01-01T01:30:00+01:30") == ref
    assert parse_utc("2026-01-01T00:00:00.250Z") == ref + dt.timedelta(milliseconds=250)
    assert parse_utc(dt.datetime(2026, 1, 1)) == ref


@pytest.mark.parametrize("bad", ["2026-13-01T00:00:00Z", "yesterday", "", None, 20260101, "2026-01-01T00:00:00Q"])
def test_parse_utc_rejects(bad):
    with pytest.raises(ConfigError) as info:
        parse_utc(bad)
    assert info.value.key == "time.start_utc"
    assert info.value.value == bad


def test_julian_date_reference_values():
    # J2000 epoch and the Unix epoch (JD 2440587.5) are exact by definition.
    assert julian_date_ut1(dt.datetime(2000, 1, 1, 12, tzinfo=UTC)) == 2451545.0
    assert julian_date_ut1(dt.datetime(1970, 1, 1, tzinfo=UTC)) == 2440587.5
    assert julian_date_ut1("2026-01-01T00:00:00Z") == 2461041.5


def test_gmst_hand_value_at_j2000():
    # IAU-1982 at T = 0: 67310.54841 s mod 86400 = 18.697374558 h = 280.46061837 deg.
    assert gmst_rad(dt.datetime(2000, 1, 1, 12, tzinfo=UTC)) == pytest.approx(
        math.radians(280.46061837), abs=1e-9
    )


def test_gmst_rate_is_sidereal():
    t0 = dt.datetime(2026, 1, 1, tzinfo=UTC)
    g0 = gmst_rad(t0)
    g1 = gmst_rad(t0 + dt.timedelta(hours=1))
    # 1 h of UT1 advances GMST by 3600 * 1.00273790935 s of sidereal time (IAU-1982 rate).
    assert _wrap_pi(g1 - g0) == pytest.approx(3600.0 * 1.00273790935 * 2 * math.pi / 86400.0, abs=1e-10)
    # omega_E (MODEL.md) is that rate to 8.5e-12 rad/s: 1.2e-7 rad over the 4 h horizon.
    assert _wrap_pi(g1 - g0) == pytest.approx(3600.0 * OMEGA_EARTH_RAD_S, abs=5e-8)


SKYFIELD_TIMES = [
    dt.datetime(2026, 1, 1, tzinfo=UTC),
    dt.datetime(2026, 1, 1, 3, 17, 41, tzinfo=UTC),
    dt.datetime(2000, 1, 1, 12, tzinfo=UTC),
    dt.datetime(2013, 7, 4, 21, 5, tzinfo=UTC),
    dt.datetime(2024, 3, 1, 18, tzinfo=UTC),
]


@pytest.mark.parametrize("when", SKYFIELD_TIMES)
def test_gmst_against_skyfield(when):
    ts = load.timescale(builtin=True)
    t = ts.from_datetime(when)
    sky_rad = t.gmst * 2 * math.pi / 24.0
    # We take UT1 = UTC; |UT1 - UTC| < 0.9 s is at most 0.9 * omega_E = 6.6e-5 rad
    # (0.45 km along-track at LEO radius). Measured at 2026-01-01: 5.1e-6 rad.
    assert abs(_wrap_pi(gmst_rad(when) - sky_rad)) < 0.9 * OMEGA_EARTH_RAD_S + 1e-6
    # Fed skyfield's UT1, only the model difference remains (IAU-1982 vs the
    # ERA-based IAU-2006 GMST): measured <= 3e-7 rad (2 m at LEO) for 1990-2026.
    ours_ut1 = gmst_rad(when + dt.timedelta(seconds=float(t.dut1)))
    assert abs(_wrap_pi(ours_ut1 - sky_rad)) < 1e-6


def test_eci_to_ecef_rotation_and_broadcast():
    rng = np.random.default_rng(1)
    r = rng.normal(size=(4, 5, 3)) * 7e6
    theta = rng.uniform(0, 2 * np.pi, size=4)
    out = eci_to_ecef(r, theta)
    for k in range(4):
        c, s = math.cos(theta[k]), math.sin(theta[k])
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(out[k], r[k] @ rot.T, rtol=0, atol=1e-6)
    # A point on the x axis after +90 deg of Earth rotation sits at -90 deg longitude.
    np.testing.assert_allclose(eci_to_ecef([1.0, 0.0, 0.0], math.pi / 2), [0.0, -1.0, 0.0], atol=1e-15)
    # Scalar theta applies to all vectors; norms are preserved.
    out2 = eci_to_ecef(r, 0.3)
    np.testing.assert_allclose(np.linalg.norm(out2, axis=-1), np.linalg.norm(r, axis=-1), rtol=1e-14)


def test_geodetic_round_trip():
    rng = np.random.default_rng(2)
    lat = rng.uniform(-90, 90, 500)
    lon = rng.uniform(-180, 180, 500)
    alt = rng.uniform(0, 2e6, 500)
    r = geodetic_to_ecef(lat, lon, alt)
    assert r.shape == (500, 3)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), R_EARTH_M + alt, rtol=1e-14)
    lat2, lon2, alt2 = ecef_to_geodetic(r)
    np.testing.assert_allclose(lat2, lat, atol=1e-9)
    np.testing.assert_allclose(_wrap_pi(np.radians(lon2 - lon)), 0.0, atol=1e-11)
    np.testing.assert_allclose(alt2, alt, atol=1e-6)  # micrometres: float64 at 8e6 m
    assert np.all((lon2 >= -180) & (lon2 < 180))
    # Against pymap3d on a sphere of radius R (geodetic = geocentric there).
    x, y, z = pymap3d.geodetic2ecef(lat, lon, alt, ell=SPHERE)
    np.testing.assert_allclose(r, np.stack([x, y, z], axis=1), rtol=0, atol=1e-6)


def test_unit_vectors_and_enu_basis():
    lat = np.array([0.0, 45.0, -30.0, 90.0])
    lon = np.array([0.0, 90.0, -120.0, 10.0])
    up = unit_vectors(lat, lon)
    np.testing.assert_allclose(up * R_EARTH_M, geodetic_to_ecef(lat, lon), atol=1e-6)
    np.testing.assert_allclose(up[0], [1, 0, 0], atol=1e-15)
    e, n, u = enu_basis(lat, lon)
    np.testing.assert_allclose(u, up, atol=1e-15)
    np.testing.assert_allclose(np.cross(e, n), u, atol=1e-15)  # right-handed
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(e[0], [0, 1, 0], atol=1e-15)


def test_elevation_azimuth_range_against_pymap3d():
    rng = np.random.default_rng(3)
    n = 400
    lat = rng.uniform(-89, 89, n)
    lon = rng.uniform(-180, 180, n)
    gs = geodetic_to_ecef(lat, lon)
    # Targets around the station at LEO-like offsets, above and below the horizon.
    sat = gs + rng.normal(size=(n, 3)) * 1.5e6
    elev, az, rng_m = elevation_azimuth_range(gs, sat)
    az_p, el_p, sr_p = pymap3d.ecef2aer(
        sat[:, 0], sat[:, 1], sat[:, 2], np.radians(lat), np.radians(lon), 0.0, ell=SPHERE, deg=False
    )
    # 1e-9 rad is 1.5 mm at 1500 km: float64 round-off, not physics.
    np.testing.assert_allclose(elev, el_p, atol=1e-9)
    np.testing.assert_allclose(_wrap_pi(az - az_p), 0.0, atol=1e-9)
    np.testing.assert_allclose(rng_m, sr_p, rtol=1e-12)
    assert np.all((az >= 0) & (az < 2 * np.pi))
    assert np.all(np.abs(elev) <= np.pi / 2)


def test_elevation_azimuth_hand_geometry():
    gs = geodetic_to_ecef(0.0, 0.0)
    overhead = geodetic_to_ecef(0.0, 0.0, 500e3)
    el, az, rg = elevation_azimuth_range(gs, overhead)
    assert el == pytest.approx(np.pi / 2, abs=1e-12)
    assert rg == pytest.approx(500e3, abs=1e-6)
    # Straight north and straight east from the equator/Greenwich point.
    el, az, rg = elevation_azimuth_range(gs, gs + [0.0, 0.0, 1e5])
    assert (el, az) == pytest.approx((0.0, 0.0), abs=1e-12)
    el, az, rg = elevation_azimuth_range(gs, gs + [0.0, 1e5, 0.0])
    assert (el, az) == pytest.approx((0.0, np.pi / 2), abs=1e-12)
    el, az, rg = elevation_azimuth_range(gs, gs + [0.0, -1e5, 0.0])
    assert az == pytest.approx(3 * np.pi / 2, abs=1e-12)
    # 1 mm west of due north at 100 km: azimuth 2 pi - 1e-8, kept below 2 pi.
    el, az, rg = elevation_azimuth_range(gs, gs + [0.0, -1e-3, 1e5])
    assert az == pytest.approx(2 * np.pi - 1e-8, abs=1e-12)
    assert az < 2 * np.pi


def test_great_circle_hand_values():
    # London (51.5074, -0.1278) - Paris (48.8566, 2.3522): haversine on R = 6371 km
    # gives 343.56 km (hand computation: dphi = -2.6508 deg, dlam = 2.4800 deg,
    # h = 5.351e-4 + 0.6224 * 0.6581 * 4.681e-4 = 7.268e-4, d = 2R asin(sqrt h)).
    d = great_circle_distance_m(51.5074, -0.1278, 48.8566, 2.3522)
    assert d == pytest.approx(343.56e3, abs=0.2e3)
    # Quarter meridian and antipodes are exact multiples of pi R.
    assert great_circle_distance_m(0, 0, 90, 0) == pytest.approx(math.pi * R_EARTH_M / 2, rel=1e-14)
    assert great_circle_distance_m(10, 20, -10, -160) == pytest.approx(math.pi * R_EARTH_M, rel=1e-12)
    # 1 deg of longitude on the equator.
    assert great_circle_distance_m(0, 179.5, 0, -179.5) == pytest.approx(math.pi * R_EARTH_M / 180, rel=1e-9)
    # Tiny separations: 1 m apart along the equator (haversine keeps digits).
    one_m_deg = math.degrees(1.0 / R_EARTH_M)
    assert great_circle_distance_m(0, 0, 0, one_m_deg) == pytest.approx(1.0, rel=1e-6)


def test_great_circle_matches_chord_geometry():
    rng = np.random.default_rng(4)
    a = rng.uniform([-90, -180], [90, 180], size=(300, 2))
    b = rng.uniform([-90, -180], [90, 180], size=(300, 2))
    d = great_circle_distance_m(a[:, 0], a[:, 1], b[:, 0], b[:, 1])
    ua, ub = unit_vectors(a[:, 0], a[:, 1]), unit_vectors(b[:, 0], b[:, 1])
    ang = np.arctan2(np.linalg.norm(np.cross(ua, ub), axis=1), (ua * ub).sum(1))
    np.testing.assert_allclose(d, R_EARTH_M * ang, rtol=0, atol=1e-3)


def test_initial_bearing():
    assert initial_bearing_rad(10, 20, 30, 20) == pytest.approx(0.0, abs=1e-15)  # due north
    assert initial_bearing_rad(0, 0, 0, 10) == pytest.approx(np.pi / 2, abs=1e-15)  # due east at the equator
    assert initial_bearing_rad(30, 20, 10, 20) == pytest.approx(np.pi, abs=1e-12)
    assert initial_bearing_rad(0, 10, 0, 0) == pytest.approx(3 * np.pi / 2, abs=1e-12)
    # Great circle leaves a non-equatorial point east-bound north of east (London -> New York
    # departs at about 288 deg, west-north-west).
    assert math.degrees(initial_bearing_rad(51.5074, -0.1278, 40.7128, -74.0060)) == pytest.approx(288.3, abs=0.2)
    # A point just west of due north must wrap into [0, 2pi), never to 2pi or below 0.
    b = initial_bearing_rad(0.0, 0.0, 10.0, -1e-15)
    assert 0.0 <= b < 2 * np.pi
    rng = np.random.default_rng(5)
    x = rng.uniform(-80, 80, size=(1000, 4))
    bb = initial_bearing_rad(x[:, 0], x[:, 1], x[:, 2], x[:, 3])
    assert np.all((bb >= 0) & (bb < 2 * np.pi))


def test_bearing_agrees_with_enu_azimuth_of_short_hop():
    # The great-circle bearing is the azimuth of the target's tangent direction.
    rng = np.random.default_rng(6)
    lat1, lon1 = rng.uniform(-70, 70, 200), rng.uniform(-180, 180, 200)
    lat2 = lat1 + rng.uniform(-0.01, 0.01, 200)
    lon2 = lon1 + rng.uniform(-0.01, 0.01, 200)
    _, az, _ = elevation_azimuth_range(geodetic_to_ecef(lat1, lon1), geodetic_to_ecef(lat2, lon2))
    b = initial_bearing_rad(lat1, lon1, lat2, lon2)
    # Over ~1 km hops the chord azimuth differs from the bearing by O(d/R) ~ 1e-4 rad.
    np.testing.assert_allclose(_wrap_pi(az - b), 0.0, atol=2e-4)


def test_footprint_at_285_km_is_about_800_km():
    z = math.radians(57.0)
    d = footprint_diameter_m(285e3, z)
    # Paper section 3: "h ~ 285 km has a footprint diameter of approximately 800 km".
    # Hand: sin(nadir) = 6371 sin 57 / 6656 = 0.802759, nadir = 53.3945 deg,
    # lambda = 3.6055 deg = 0.062928 rad, D = 2 * 6371 km * 0.062928 = 801.8 km.
    assert d == pytest.approx(800e3, abs=40e3)
    assert d == pytest.approx(801.8e3, abs=0.2e3)


def test_footprint_geometry_is_the_zenith_cap():
    # A station at central angle lambda from the sub-satellite point sees the
    # satellite at zenith exactly z_max (independent check of the sine rule).
    for h in (285e3, 550e3, 1400e3):
        for z_deg in (20.0, 57.0, 80.0):
            lam = footprint_central_angle_rad(h, math.radians(z_deg))
            gs = geodetic_to_ecef(0.0, math.degrees(lam))
            sat = geodetic_to_ecef(0.0, 0.0, h)
            el, _, _ = elevation_azimuth_range(gs, sat)
            assert math.degrees(np.pi / 2 - el) == pytest.approx(z_deg, abs=1e-9)


def test_footprint_monotone_in_altitude():
    h = np.linspace(285e3, 1400e3, 200)
    d = footprint_diameter_m(h, math.radians(57.0))
    assert np.all(np.diff(d) > 0)
    assert footprint_diameter_m(550e3, 0.0) == 0.0
