"""Tests of satqnet_core.link: Gaussian-beam transmissivity and visibility (MODEL.md section 5)."""

import math

import numpy as np
import pytest

import satqnet_core.link as link_mod
from satqnet_core.earth import R_EARTH_M, elevation_azimuth_range, geodetic_to_ecef
from satqnet_core.errors import ConfigError
from satqnet_core.link import LinkModel, visible_pairs_dense

Z_MAX = math.radians(57.0)


def test_defaults_are_model_defaults():
    lm = LinkModel.from_config({})
    assert lm == LinkModel() == LinkModel.from_config(None)
    assert lm.aperture_radius_m == 0.5
    assert lm.beam_waist_m == 0.10
    assert lm.wavelength_m == pytest.approx(810e-9, rel=1e-15)
    assert lm.zenith_transmission == 0.8
    assert lm.source_rate_hz == 1e8
    assert lm.min_rate_hz == 1.0
    assert lm.max_zenith_rad == pytest.approx(Z_MAX, rel=1e-15)


def test_from_config_converts_units():
    lm = LinkModel.from_config({"wavelength_nm": 1550, "max_zenith_deg": 60, "source_rate_hz": 1e9,
                                "unrelated_future_key": 3})
    assert lm.wavelength_m == pytest.approx(1.55e-6, rel=1e-15)
    assert lm.max_zenith_rad == pytest.approx(math.pi / 3, rel=1e-15)
    assert lm.cos_max_zenith == pytest.approx(0.5, rel=1e-14)
    assert lm.source_rate_hz == 1e9
    assert lm.aperture_radius_m == 0.5


@pytest.mark.parametrize(
    "key, value",
    [
        ("aperture_radius_m", 0.0),
        ("aperture_radius_m", -1.0),
        ("beam_waist_m", 0),
        ("wavelength_nm", -810),
        ("source_rate_hz", 0.0),
        ("min_rate_hz", -1.0),
        ("zenith_transmission", 0.0),
        ("zenith_transmission", 1.2),
        ("max_zenith_deg", 0.0),
        ("max_zenith_deg", 90.0),
        ("max_zenith_deg", "57"),
        ("beam_waist_m", float("inf")),
        ("source_rate_hz", True),
    ],
)
def test_from_config_validation(key, value):
    with pytest.raises(ConfigError) as info:
        LinkModel.from_config({key: value})
    assert info.value.key == f"link.{key}"
    assert info.value.value == value


def test_hand_computed_eta():
    lm = LinkModel()
    # z_R = pi w0^2 / lambda = pi * 0.01 / 810e-9 = 38785.09 m.
    assert lm.rayleigh_range_m == pytest.approx(38785.09, abs=0.01)
    # d = 600 km at zenith: w = 0.1 sqrt(1 + (600000 / 38785.09)^2) = 1.550215 m,
    # eta_geo = 1 - exp(-2 * 0.25 / 1.550215^2) = 1 - exp(-0.208057) = 0.187841,
    # eta_atm = 0.8, eta = 0.150273.
    assert lm.beam_radius_m(600e3) == pytest.approx(1.550215, abs=1e-6)
    assert lm.eta_geo(600e3) == pytest.approx(0.187841, abs=1e-6)
    assert lm.eta_atm(1.0) == pytest.approx(0.8, abs=1e-15)
    assert lm.eta(600e3, 1.0) == pytest.approx(0.150273, abs=1e-6)
    # d = 1200 km at z = 50 deg: w = 3.095588 m, eta_geo = 1 - exp(-0.052178) = 0.050840,
    # eta_atm = 0.8^(1 / cos 50 deg) = 0.8^1.555724 = 0.706699, eta = 0.035928.
    c50 = math.cos(math.radians(50.0))
    assert lm.beam_radius_m(1200e3) == pytest.approx(3.095588, abs=1e-6)
    assert lm.eta_geo(1200e3) == pytest.approx(0.050840, abs=1e-6)
    assert lm.eta_atm(c50) == pytest.approx(0.706699, abs=1e-6)
    assert lm.eta(1200e3, c50) == pytest.approx(0.035928, abs=1e-6)
    # Pair served by one satellite: R_s eta_i eta_j = 1e8 * 0.150273 * 0.035928 = 5.399e5 /s.
    assert lm.pair_rate_hz(lm.eta(600e3, 1.0), lm.eta(1200e3, c50)) == pytest.approx(5.3990e5, rel=1e-4)


def test_eta_vectorised_and_broadcast():
    lm = LinkModel()
    d = np.array([[500e3], [1000e3]])
    cz = np.array([1.0, 0.8, 0.6])
    out = lm.eta(d, cz)
    assert out.shape == (2, 3)
    assert out[1, 2] == pytest.approx(float(lm.eta_geo(1000e3)) * 0.8 ** (1 / 0.6), rel=1e-14)


def test_eta_monotone_in_range_and_zenith():
    lm = LinkModel()
    d = np.linspace(300e3, 3000e3, 500)
    assert np.all(np.diff(lm.eta_geo(d)) < 0)
    cz = np.cos(np.linspace(0.0, Z_MAX, 200))
    assert np.all(np.diff(lm.eta_atm(cz)) < 0)
    assert np.all(np.diff(lm.eta(800e3, cz)) < 0)
    # Far field: eta_geo -> 2 a_R^2 / w^2 ~ 2 a_R^2 z_R^2 / (w0^2 d^2), i.e. 1/d^2.
    far = lm.eta_geo(np.array([1e9, 2e9]))  # x = 2 a_R^2 / w^2 ~ 8e-8: second order negligible
    assert far[0] / far[1] == pytest.approx(4.0, rel=1e-6)
    # At or below the horizon there is no link.
    np.testing.assert_array_equal(lm.eta_atm([0.0, -0.5]), [0.0, 0.0])


def test_min_rate_filter():
    lm = LinkModel.from_config({"min_rate_hz": 1e6})
    strong = float(lm.eta(600e3, 1.0))
    weak = float(lm.eta(1200e3, math.cos(math.radians(50.0))))
    rates = lm.pair_rate_hz([strong, strong, weak], [strong, weak, weak])  # 2.26e6, 5.40e5, 1.29e5 /s
    np.testing.assert_array_equal(lm.feasible(rates), [True, False, False])
    assert lm.feasible(1e6) and not lm.feasible(np.nextafter(1e6, 0))  # R_ij >= R_min is inclusive
    # With the default R_min = 1 /s every in-footprint pair at 550 km is feasible.
    assert LinkModel().feasible(LinkModel().pair_rate_hz(weak, weak))


def test_visible_pairs_hand_geometry():
    h = 550e3
    sat = geodetic_to_ecef(0.0, 0.0, h)[None, :]
    # Stations: under the satellite, 2 deg east, 2 deg west (same range as east),
    # and 10 deg east (outside the 57 deg cap: its half-angle is 5.04 deg at 550 km).
    gs = geodetic_to_ecef([0.0, 0.0, 0.0, 0.0], [0.0, 2.0, -2.0, 10.0])
    s, g, rng, cz = visible_pairs_dense(sat, gs, Z_MAX)
    np.testing.assert_array_equal(s, [0, 0, 0])
    np.testing.assert_array_equal(g, [0, 1, 2])  # nearest first, then the tie by station id
    assert s.dtype == g.dtype == np.int32
    assert rng[0] == pytest.approx(h, abs=1e-6)
    assert cz[0] == pytest.approx(1.0, abs=1e-15)
    assert rng[1] == rng[2]
    # 2 deg off: chord law d^2 = R^2 + (R+h)^2 - 2 R (R+h) cos 2deg.
    a = R_EARTH_M + h
    d_hand = math.sqrt(R_EARTH_M**2 + a**2 - 2 * R_EARTH_M * a * math.cos(math.radians(2)))
    assert rng[1] == pytest.approx(d_hand, rel=1e-12)
    # Zenith cosine from the same triangle: cos z = ((R+h) cos 2deg - R) / d.
    assert cz[1] == pytest.approx(((R_EARTH_M + h) * math.cos(math.radians(2)) - R_EARTH_M) / d_hand, rel=1e-12)


def test_visible_pairs_cut_at_z_max():
    h = 550e3
    sat = geodetic_to_ecef(0.0, 0.0, h)[None, :]
    lam_deg = math.degrees(Z_MAX - math.asin(R_EARTH_M * math.sin(Z_MAX) / (R_EARTH_M + h)))
    gs = geodetic_to_ecef(0.0, [lam_deg - 1e-6, lam_deg + 1e-6])  # 0.1 m inside / outside the cap
    _, g, _, cz = visible_pairs_dense(sat, gs, Z_MAX)
    np.testing.assert_array_equal(g, [0])
    assert cz[0] >= math.cos(Z_MAX)


def test_visible_pairs_against_elevation_reference():
    rng = np.random.default_rng(7)
    n_sat, n_gs = 300, 250
    sat = geodetic_to_ecef(rng.uniform(-60, 60, n_sat), rng.uniform(-180, 180, n_sat), 550e3)
    gs = geodetic_to_ecef(rng.uniform(-60, 60, n_gs), rng.uniform(-180, 180, n_gs))
    s, g, rng_m, cz = visible_pairs_dense(sat, gs, Z_MAX)
    elev, _, rr = elevation_azimuth_range(gs[None, :, :], sat[:, None, :])
    vis = (np.pi / 2 - elev) <= Z_MAX
    assert s.size == np.count_nonzero(vis) > 0
    np.testing.assert_array_equal(vis[s, g], True)
    np.testing.assert_allclose(rng_m, rr[s, g], rtol=1e-12)
    np.testing.assert_allclose(cz, np.sin(elev[s, g]), atol=1e-12)
    # Sorted by (sat, range, station).
    key = np.lexsort((g, rng_m, s))
    np.testing.assert_array_equal(key, np.arange(s.size))
    assert np.all(np.diff(s) >= 0)


def test_visible_pairs_blocks_and_empty():
    rng = np.random.default_rng(8)
    sat = geodetic_to_ecef(rng.uniform(-60, 60, 50), rng.uniform(-180, 180, 50), 550e3)
    gs = geodetic_to_ecef(rng.uniform(-60, 60, 80), rng.uniform(-180, 180, 80))
    full = visible_pairs_dense(sat, gs, Z_MAX)
    old = link_mod._PAIR_BLOCK_ELEMENTS
    try:
        link_mod._PAIR_BLOCK_ELEMENTS = 3 * 80  # force 3-satellite blocks
        blocked = visible_pairs_dense(sat, gs, Z_MAX)
    finally:
        link_mod._PAIR_BLOCK_ELEMENTS = old
    for a, b in zip(full, blocked):
        np.testing.assert_array_equal(a, b)
    empty = visible_pairs_dense(np.empty((0, 3)), gs, Z_MAX)
    assert all(x.size == 0 for x in empty)
    assert empty[0].dtype == np.int32
