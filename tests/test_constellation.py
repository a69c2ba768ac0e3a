"""Tests of satqnet_core.constellation: Walker placement, ADS, propagation (MODEL.md section 2)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from sgp4.api import WGS72, Satrec

from satqnet_core.constellation import Constellation, Shell
from satqnet_core.earth import OMEGA_EARTH_RAD_S, R_EARTH_M, ecef_to_geodetic, eci_to_ecef
from satqnet_core.errors import ConfigError

MU = 3.986004418e14  # m^3/s^2, MODEL.md section 1, typed out independently of the module
FOUR_HOURS_S = 14400.0


def _sgp4_circular(n_rad_s, inc_rad, raan_rad, u0_rad):
    """SGP4 satellite whose *Brouwer* mean orbit is our circular orbit.

    sgp4init takes a Kozai mean motion and converts it to the Brouwer mean
    motion n'' that defines its mean semi-major axis a'' = (xke / n'')^(2/3)
    and its secular rates. Our model is a circular orbit of radius a = R + h
    with n = sqrt(mu / a^3), so the fair comparison sets n'' = n (a'' then
    equals a to 2 m, the WGS72 vs WGS84 mu difference). We iterate the Kozai
    input until SGP4's n'' (read back from ``satrec.a``) matches. Passing
    n directly as no_kozai instead would offset a'' by the J2 Kozai term
    (up to 3 km for the 98 deg shell) and the comparison would measure the
    element convention, not the dynamics. e = 0 puts the whole initial
    argument of latitude in the mean anomaly (argpo = 0).
    """
    target = n_rad_s * 60.0  # rad/min
    no_kozai = target
    for _ in range(6):
        sat = Satrec()
        # epoch 2026-01-01T00:00Z = 27760.0 days since 1949-12-31 00:00 UT (JD 2461041.5)
        sat.sgp4init(WGS72, "i", 1, 27760.0, 0.0, 0.0, 0.0, 0.0, 0.0, inc_rad, u0_rad, no_kozai, raan_rad)
        n_brouwer = sat.xke / sat.a**1.5
        no_kozai *= target / n_brouwer
    assert abs(sat.xke / sat.a**1.5 / target - 1.0) < 1e-12
    return sat


def _sgp4_positions_m(sat, t_rel_s):
    jd = np.full(t_rel_s.shape, sat.jdsatepoch)
    err, r_km, _ = sat.sgp4_array(jd, sat.jdsatepochF + t_rel_s / 86400.0)
    assert not err.any()
    return r_km * 1e3


def _max_sgp4_deviation_m(j2_secular):
    """Max over 4 h and over sampled satellites of |r_ours - r_sgp4| per shell (TEME vs ECI).

    Both frames are inertial with the same equator and x axis as far as the
    orbit model is concerned: RAAN is measured from the same axis in both,
    so the positions are compared directly (no GMST involved).
    """
    c = Constellation.from_ads(550, 20, 6, 0.1, j2_secular=j2_secular)  # 18 planes @53, 2 @98
    t = np.arange(0.0, FOUR_HOURS_S + 1.0, 30.0)
    r = c.positions_eci_m(t)
    picks = [0, 17, 50, 107, 108, 115, 119]
    worst = {}
    for k in picks:
        sat = _sgp4_circular(c.mean_motion_rad_s[k], c.inclination_rad[k], c.raan0_rad[k], c.u0_rad[k])
        dev = np.linalg.norm(_sgp4_positions_m(sat, t) - r[:, k], axis=1).max()
        shell = int(c.shell_id[k])
        worst[shell] = max(worst.get(shell, 0.0), dev)
    return worst


def test_two_body_drift_from_sgp4_is_the_j2_secular_drift():
    worst = _max_sgp4_deviation_m(j2_secular=False)
    # Measured: 76 km (53 deg shell), 140 km (98 deg shell). Expected from the J2
    # secular along-track rate 3/4 n J2 (Re/a)^2 (8 cos^2 i - 2) over 4 h:
    # 68 km at 53 deg, 139 km at 98 deg, plus the node drift. A two-body model
    # that ignores J2 must be off by that much, and not by much more.
    assert 50e3 < worst[0] < 100e3
    assert 110e3 < worst[1] < 200e3


def test_j2_secular_tracks_sgp4_within_20_km():
    worst = _max_sgp4_deviation_m(j2_secular=True)
    # Measured: 12 km (53 deg), 17 km (98 deg), periodic, not growing: SGP4 adds
    # J2 short-period terms and the J3 long-period eccentricity (~8e-4, +-6 km radial).
    assert worst[0] < 20e3
    assert worst[1] < 20e3


def test_j2_rates_match_sgp4_secular_rates():
    c = Constellation.from_ads(550, 4, 1, 0.5, j2_secular=True)
    for k in (0, 2):
        sat = _sgp4_circular(c.mean_motion_rad_s[k], c.inclination_rad[k], c.raan0_rad[k], c.u0_rad[k])
        # SGP4 adds second-order J2 and J4 terms: measured <= 6.7e-10 rad/s on the
        # node rate (70 m over 4 h) and <= 2.2e-9 rad/s on du/dt (0.2 km over 4 h).
        assert c.raan_rate_rad_s[k] == pytest.approx(sat.nodedot / 60, abs=1e-9)
        assert c.u_rate_rad_s[k] == pytest.approx((sat.mdot + sat.argpdot) / 60, abs=3e-9)
        # ... while the J2 rates themselves are much larger than those tolerances.
        assert abs(c.raan_rate_rad_s[k]) > 2e-7


def test_radius_is_constant_and_plane_is_fixed():
    c = Constellation.from_ads(550, 12, 5, 0.25)
    t = np.linspace(0, FOUR_HOURS_S, 97)
    r = c.positions_eci_m(t)
    assert r.shape == (97, 60, 3) and r.dtype == np.float64
    # 1e-6 m: float64 round-off at 7e6 m.
    np.testing.assert_allclose(np.linalg.norm(r, axis=2), R_EARTH_M + 550e3, rtol=0, atol=1e-6)
    inc = np.radians(np.where(c.shell_id == 0, 53.0, 98.0))
    raan = c.raan0_rad
    normal = np.stack([np.sin(raan) * np.sin(inc), -np.cos(raan) * np.sin(inc), np.cos(inc)], axis=1)
    np.testing.assert_allclose((r * normal).sum(axis=2), 0.0, atol=1e-6)
    # Prograde for i < 90: angular momentum along +normal.
    h = np.cross(r[0], r[1] - r[0])
    assert np.all((h * normal).sum(axis=1) > 0)


def test_period_matches_numerical_revisit():
    c = Constellation.from_shells([Shell(550, 53, 1, 1)])
    period_hand_s = 2 * math.pi * math.sqrt((6371e3 + 550e3) ** 3 / MU)  # 5730.1 s
    assert period_hand_s == pytest.approx(5730.1, abs=0.1)
    assert c.primary_period_s == pytest.approx(period_hand_s, rel=1e-12)
    r0 = c.positions_eci_m(0.0)[0, 0]
    normal = np.array([0.0, -math.sin(math.radians(53)), math.cos(math.radians(53))])

    def signed_angle(t):
        r = c.positions_eci_m(t)[0, 0]
        return math.atan2(np.dot(np.cross(r0, r), normal), np.dot(r0, r))

    # u returns to u0 (signed angle crosses 0 from below) one period later.
    t_rev = brentq(signed_angle, 0.9 * period_hand_s, 1.1 * period_hand_s, xtol=1e-9)
    assert t_rev == pytest.approx(period_hand_s, abs=1e-6)


def test_equatorial_ground_track_drifts_at_n_minus_omega_e():
    c = Constellation.from_shells([Shell(550, 0, 1, 1)])
    n = math.sqrt(MU / (6371e3 + 550e3) ** 3)
    t = np.arange(0.0, 600.0, 10.0)
    lat, lon, alt = ecef_to_geodetic(c.positions_ecef_m(t, gmst0_rad=1.0)[:, 0])
    np.testing.assert_allclose(lat, 0.0, atol=1e-9)
    np.testing.assert_allclose(alt, 550e3, atol=1e-6)
    rate = np.diff(np.unwrap(np.radians(lon))) / 10.0
    np.testing.assert_allclose(rate, n - OMEGA_EARTH_RAD_S, rtol=1e-9)
    # At t = 0 the satellite (u0 = 0, RAAN 0 -> ECI x axis) sits at longitude -GMST0.
    assert lon[0] == pytest.approx(-math.degrees(1.0), abs=1e-9)


def test_positions_ecef_is_rotated_eci():
    c = Constellation.from_ads(700, 6, 3, 0.2, j2_secular=True)
    t = np.array([0.0, 13.0, 3600.0])
    gmst0 = 2.5
    np.testing.assert_array_equal(
        c.positions_ecef_m(t, gmst0), eci_to_ecef(c.positions_eci_m(t), gmst0 + OMEGA_EARTH_RAD_S * t)
    )


def test_vectorised_epochs_equal_single_epochs():
    c = Constellation.from_ads(550, 10, 4, 0.1, phasing=3, j2_secular=True)
    t = np.array([0.0, 1.0, 777.0, 14399.0])
    batch = c.positions_eci_m(t)
    for k, tk in enumerate(t):
        np.testing.assert_array_equal(batch[k], c.positions_eci_m(tk)[0])


def test_walker_placement_and_ids():
    sh = Shell(altitude_km=600, inclination_deg=60, planes=5, sats_per_plane=4, raan_span_deg=180,
               raan0_deg=10, phasing=2)
    c = Constellation.from_shells([sh])
    assert c.n_satellites == 20
    assert c.shell_id.dtype == c.plane_id.dtype == c.slot_id.dtype == np.int32
    np.testing.assert_array_equal(c.plane_id, np.repeat(np.arange(5), 4))
    np.testing.assert_array_equal(c.slot_id, np.tile(np.arange(4), 5))
    # RAAN_p = raan0 + span p / P: 10, 46, 82, 118, 154 deg.
    np.testing.assert_allclose(np.degrees(c.raan0_rad[::4]), [10, 46, 82, 118, 154], atol=1e-12)
    # u0 = 360 s / S + 360 F p / (P S): plane 3 slot 1 -> 90 + 360*2*3/20 = 198 deg.
    k = 3 * 4 + 1
    assert math.degrees(c.u0_rad[k]) == pytest.approx(198.0, abs=1e-12)
    # Check the geometry too: at t = 0, satellite k is u0 from its ascending node.
    r = c.positions_eci_m(0.0)[0, k]
    node = np.array([math.cos(c.raan0_rad[k]), math.sin(c.raan0_rad[k]), 0.0])
    assert math.degrees(math.acos(np.dot(r, node) / np.linalg.norm(r))) == pytest.approx(360 - 198, abs=1e-9)
    assert r[2] < 0  # 198 deg past the node is south of the equator


def test_full_span_walker_spacing():
    c = Constellation.from_ads(550, 120, 21, 0.0)
    raan = np.degrees(c.raan0_rad[c.slot_id == 0])
    np.testing.assert_allclose(np.diff(raan), 3.0, atol=1e-9)
    assert c.n_satellites == 120 * 21


@pytest.mark.parametrize(
    "planes, f_polar, n_polar",
    [(120, 0.1, 12), (30, 0.15, 5), (30, 0.0, 0), (10, 0.05, 1), (10, 0.04, 0), (7, 1.0, 7), (360, 0.2, 72)],
)
def test_ads_plane_split(planes, f_polar, n_polar):
    c = Constellation.from_ads(550, planes, 3, f_polar)
    n_primary = planes - n_polar
    shells = [s for s in ((n_primary, 53.0), (n_polar, 98.0)) if s[0] > 0]
    assert [(s.planes, s.inclination_deg) for s in c.shells] == shells
    assert c.n_satellites == planes * 3  # N_sat = P * S
    assert all(s.altitude_km == 550 and s.sats_per_plane == 3 for s in c.shells)
    # Satellite order: shell by shell, the primary shell first.
    assert np.all(np.diff(c.shell_id) >= 0)
    assert np.count_nonzero(c.shell_id == 0) == shells[0][0] * 3
    inc_deg = np.degrees(c.inclination_rad)
    np.testing.assert_allclose(inc_deg, np.repeat([s[1] for s in shells], [s[0] * 3 for s in shells]))


def test_ads_ids_and_primary_period():
    c = Constellation.from_ads(1000, 20, 4, 0.1)
    assert [s.planes for s in c.shells] == [18, 2]
    np.testing.assert_array_equal(c.shell_id, np.r_[np.zeros(72), np.ones(8)])
    np.testing.assert_array_equal(c.plane_id, np.r_[np.repeat(np.arange(18), 4), np.repeat(np.arange(2), 4)])
    np.testing.assert_array_equal(c.slot_id, np.tile(np.arange(4), 20))
    assert c.primary_period_s == pytest.approx(2 * math.pi * math.sqrt((6371e3 + 1000e3) ** 3 / MU), rel=1e-12)
    # Polar-only ADS: its (only) shell is the first one and sets the period.
    polar = Constellation.from_ads(1000, 5, 4, 1.0, polar_inclination_deg=98)
    assert polar.shells[0].inclination_deg == 98
    assert polar.primary_period_s == pytest.approx(c.primary_period_s, rel=1e-12)


def test_from_shells_accepts_mappings():
    c = Constellation.from_shells(
        [{"altitude_km": 550, "inclination_deg": 53, "planes": 3, "sats_per_plane": 2},
         {"altitude_km": 1200, "inclination_deg": 87.9, "planes": 2, "sats_per_plane": 5, "raan0_deg": 5.0}]
    )
    assert c.n_satellites == 16
    assert c.shells[1] == Shell(1200, 87.9, 2, 5, raan0_deg=5.0)
    np.testing.assert_allclose(np.linalg.norm(c.positions_eci_m(0.0)[0, 6:], axis=1), R_EARTH_M + 1200e3)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"altitude_km": 0}, "constellation.altitude_km"),
        ({"altitude_km": -5}, "constellation.altitude_km"),
        ({"altitude_km": float("nan")}, "constellation.altitude_km"),
        ({"planes": 0}, "constellation.planes"),
        ({"planes": 12.5}, "constellation.planes"),
        ({"sats_per_plane": 0}, "constellation.sats_per_plane"),
        ({"polar_fraction": -0.1}, "constellation.polar_fraction"),
        ({"polar_fraction": 1.5}, "constellation.polar_fraction"),
        ({"primary_inclination_deg": 181}, "constellation.primary_inclination_deg"),
        ({"polar_inclination_deg": -1}, "constellation.polar_inclination_deg"),
        ({"raan_span_deg": 0}, "constellation.raan_span_deg"),
        ({"raan_span_deg": 361}, "constellation.raan_span_deg"),
        ({"phasing": 12}, "constellation.phasing"),
        ({"phasing": -1}, "constellation.phasing"),
        ({"phasing": 1.5}, "constellation.phasing"),
        ({"j2_secular": "yes"}, "constellation.j2_secular"),
    ],
)
def test_from_ads_validation(kwargs, key):
    args = dict(altitude_km=550, planes=12, sats_per_plane=4, polar_fraction=0.1)
    args.update(kwargs)
    with pytest.raises(ConfigError) as info:
        Constellation.from_ads(**args)
    assert info.value.key == key


def test_from_shells_validation_names_the_shell():
    good = Shell(550, 53, 4, 4)
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([good, Shell(550, 53, 4, 4, phasing=4)])
    assert info.value.key == "constellation.shells[1].phasing"
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([{"altitude_km": 550, "inclination_deg": 53, "planes": 2}])
    assert info.value.key == "constellation.shells[0].sats_per_plane"
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([{"altitude_km": 550, "inclination_deg": 53, "planes": 2,
                                    "sats_per_plane": 1, "ecc": 0.1}])
    assert info.value.key == "constellation.shells[0].ecc"
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([])
    assert info.value.key == "constellation.shells"
