"""Visibility and the Gaussian-beam satellite-ground link model (MODEL.md section 5).

:class:`LinkModel` turns slant range and zenith angle into a transmissivity
eta = eta_geo * eta_atm and a pair rate R_s * eta_i * eta_j.
:func:`visible_pairs_dense` is the exact dense reference for visibility that
the numba kernels are tested against.
"""

import dataclasses
import math

import numpy as np

from . import schema

__all__ = ["LINK_DEFAULTS", "LinkModel", "visible_pairs_dense"]

# Paper table of parameters and MODEL.md section 5 / 11 defaults (schema.FIELDS).
LINK_DEFAULTS = schema.section_defaults("link")

_PAIR_BLOCK_ELEMENTS = 1 << 21  # satellites x stations per block, ~50 MB of float64 temporaries


@dataclasses.dataclass(frozen=True)
class LinkModel:
    """Gaussian-beam downlink with clear-sky atmospheric loss (MODEL.md section 5).

    Parameters
    ----------
    aperture_radius_m : float
        Receiver aperture radius a_R, m.
    beam_waist_m : float
        Beam waist w0 at the satellite, m.
    wavelength_m : float
        Wavelength lambda, m.
    zenith_transmission : float
        Atmospheric transmission at zenith eta_zen, in (0, 1].
    source_rate_hz : float
        Entangled-pair source rate R_s, 1/s.
    min_rate_hz : float
        Edge feasibility threshold R_min, 1/s.
    max_zenith_rad : float
        Visibility cutoff z_max, rad.
    """

    aperture_radius_m: float = 0.5
    beam_waist_m: float = 0.10
    wavelength_m: float = 810.0e-9
    zenith_transmission: float = 0.8
    source_rate_hz: float = 1.0e8
    min_rate_hz: float = 1.0
    max_zenith_rad: float = math.radians(57.0)

    @classmethod
    def from_config(cls, link_cfg=None):
        """Build from the MODEL.md section 11 ``link:`` mapping (km/deg/nm keys).

        Parameters
        ----------
        link_cfg : mapping, optional
            Keys ``aperture_radius_m, beam_waist_m, wavelength_nm,
            zenith_transmission, source_rate_hz, min_rate_hz, max_zenith_deg``;
            missing keys take the MODEL.md defaults, other keys are ignored
            (the schema is validated by ``config.py``).

        Returns
        -------
        LinkModel

        Raises
        ------
        ConfigError
            Naming ``link.<key>``, for a value outside its schema range
            (``satqnet_core.schema``; e.g. ``wavelength_nm`` in [100, 1e5],
            ``max_zenith_deg`` in (0, 90)).
        """
        cfg = dict(LINK_DEFAULTS)
        if link_cfg:
            cfg.update({k: v for k, v in dict(link_cfg).items() if k in LINK_DEFAULTS})
        v = {k: schema.check(f"link.{k}", cfg[k]) for k in LINK_DEFAULTS}
        return cls(
            aperture_radius_m=v["aperture_radius_m"],
            beam_waist_m=v["beam_waist_m"],
            wavelength_m=v["wavelength_nm"] / 1e9,
            zenith_transmission=v["zenith_transmission"],
            source_rate_hz=v["source_rate_hz"],
            min_rate_hz=v["min_rate_hz"],
            max_zenith_rad=math.radians(v["max_zenith_deg"]),
        )

    @property
    def rayleigh_range_m(self):
        """Rayleigh range z_R = pi w0^2 / lambda, m (MODEL.md section 5)."""
        return math.pi * self.beam_waist_m**2 / self.wavelength_m

    @property
    def cos_max_zenith(self):
        """cos(z_max): a pair is visible iff its cos_zenith is >= this."""
        return math.cos(self.max_zenith_rad)

    def beam_radius_m(self, d_m):
        """Gaussian beam radius w(d) = w0 sqrt(1 + (d / z_R)^2), m (MODEL.md section 5).

        Parameters
        ----------
        d_m : array_like
            Slant range, m.
        """
        x = np.asarray(d_m, dtype=np.float64) / self.rayleigh_range_m
        return self.beam_waist_m * np.sqrt(1.0 + x * x)

    def eta_geo(self, d_m):
        """Aperture collection of the beam, 1 - exp(-2 a_R^2 / w(d)^2) (MODEL.md section 5).

        Parameters
        ----------
        d_m : array_like
            Slant range, m.

        Returns
        -------
        numpy.ndarray
            Geometric efficiency in (0, 1].
        """
        w = self.beam_radius_m(d_m)
        # -expm1 keeps the small-ratio regime (long ranges) accurate.
        return -np.expm1(-2.0 * self.aperture_radius_m**2 / (w * w))

    def eta_atm(self, cos_zenith):
        """Clear-sky atmospheric transmission eta_zen ** sec(z) (MODEL.md section 5).

        Parameters
        ----------
        cos_zenith : array_like
            Cosine of the zenith angle at the station; <= 0 (at or below the
            horizon) gives 0.

        Returns
        -------
        numpy.ndarray
            Transmission in [0, 1].
        """
        c = np.asarray(cos_zenith, dtype=np.float64)
        log_zen = math.log(self.zenith_transmission)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.exp(log_zen / c)
        return np.where(c > 0.0, out, 0.0)

    def eta(self, d_m, cos_zenith):
        """Total transmissivity eta_geo(d) * eta_atm(z) (MODEL.md section 5).

        Parameters
        ----------
        d_m : array_like
            Slant range, m.
        cos_zenith : array_like
            Cosine of the zenith angle; broadcast with ``d_m``.
        """
        return self.eta_geo(d_m) * self.eta_atm(cos_zenith)

    def pair_rate_hz(self, eta_i, eta_j):
        """Entanglement rate R_s eta_i eta_j of a pair served by one satellite, 1/s (MODEL.md section 5)."""
        return self.source_rate_hz * np.asarray(eta_i, dtype=np.float64) * np.asarray(eta_j, dtype=np.float64)

    def feasible(self, rate_hz):
        """Whether pair rates reach R_min (MODEL.md section 5: R_ij >= R_min)."""
        return np.asarray(rate_hz, dtype=np.float64) >= self.min_rate_hz


def visible_pairs_dense(sat_ecef_m, station_ecef_m, max_zenith_rad):
    """All visible (satellite, station) pairs of one epoch, dense reference (MODEL.md section 5).

    cos_zenith = up_g . (r_s - r_g) / |r_s - r_g| with up_g the station's unit
    position; a pair is visible iff cos_zenith >= cos(z_max).

    Parameters
    ----------
    sat_ecef_m : array_like, shape (n_sat, 3)
        Satellite positions, m (any common Earth-centred frame with the stations).
    station_ecef_m : array_like, shape (N, 3)
        Station positions, m.
    max_zenith_rad : float
        Zenith cutoff z_max, rad.

    Returns
    -------
    sat_idx : numpy.ndarray of int32
    station_idx : numpy.ndarray of int32
    range_m : numpy.ndarray of float64
        Slant range, m.
    cos_zenith : numpy.ndarray of float64
        Sorted by (sat_idx, range_m, station_idx). O(n_sat * N) time, memory
        bounded by processing satellites in blocks.
    """
    sats = np.asarray(sat_ecef_m, dtype=np.float64).reshape(-1, 3)
    gs = np.asarray(station_ecef_m, dtype=np.float64).reshape(-1, 3)
    up = gs / np.linalg.norm(gs, axis=1, keepdims=True)
    cos_max = math.cos(max_zenith_rad)
    n_sat, n_gs = sats.shape[0], gs.shape[0]
    block = max(1, _PAIR_BLOCK_ELEMENTS // max(1, n_gs))
    parts = []
    for start in range(0, n_sat, block):
        d = sats[start:start + block, None, :] - gs[None, :, :]
        rng = np.sqrt(np.einsum("sgk,sgk->sg", d, d))
        along_up = np.einsum("sgk,gk->sg", d, up)
        with np.errstate(divide="ignore", invalid="ignore"):
            cz = along_up / rng
        s_loc, g = np.nonzero((rng > 0.0) & (cz >= cos_max))
        parts.append((s_loc + start, g, rng[s_loc, g], cz[s_loc, g]))
    if parts:
        s_idx = np.concatenate([p[0] for p in parts]).astype(np.int32)
        g_idx = np.concatenate([p[1] for p in parts]).astype(np.int32)
        rng_m = np.concatenate([p[2] for p in parts])
        cz = np.concatenate([p[3] for p in parts])
    else:
        s_idx = np.empty(0, np.int32)
        g_idx = np.empty(0, np.int32)
        rng_m = np.empty(0, np.float64)
        cz = np.empty(0, np.float64)
    order = np.lexsort((g_idx, rng_m, s_idx))
    return s_idx[order], g_idx[order], rng_m[order], cz[order]
