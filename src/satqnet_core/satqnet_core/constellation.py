"""Shells, Walker placement, the augmented dual shell and propagation (MODEL.md section 2).

A :class:`Constellation` holds one row per satellite (ordered shell by shell,
plane by plane, slot by slot) and propagates circular orbits in closed form,
vectorised over epochs and satellites. Two-body motion is the model; an
optional secular J2 drift of the node and of the argument of latitude goes
beyond the paper (``constellation.j2_secular``, off by default).

With J2 on, a = R + h is read as the *mean* (Brouwer) semi-major axis and
n = sqrt(mu / a^3) as its mean motion, the convention of SGP4's internal
``no_unkozai``; the rates add the first-order secular J2 terms. Against SGP4
initialised with that Brouwer mean motion (tests/test_constellation.py) the
positions agree within 17 km over 4 h (SGP4's short-period J2 and long-period
J3 terms), against 76-160 km for plain two-body motion.
"""

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from . import schema
from .earth import MU_EARTH_M3_S2, OMEGA_EARTH_RAD_S, R_EARTH_M, eci_to_ecef
from .errors import ConfigError

__all__ = ["J2_EARTH", "R_EQUATOR_J2_M", "Shell", "Constellation"]

J2_EARTH = 1.08262668e-3  # EGM96 / WGS84 zonal J2, used only with j2_secular
R_EQUATOR_J2_M = 6378.137e3  # WGS84 equatorial radius, the reference radius of J2

_SHELL_FIELDS = tuple(f.name for f in schema.SHELL_FIELDS)
_SHELL_REQUIRED = tuple(f.name for f in schema.SHELL_FIELDS if f.default is None)


@dataclasses.dataclass(frozen=True)
class Shell:
    """One Walker shell (MODEL.md section 2).

    Parameters
    ----------
    altitude_km : float
        Altitude h above the mean-radius sphere, km.
    inclination_deg : float
        Inclination i, degrees in [0, 180].
    planes : int
        Number of orbital planes P_k.
    sats_per_plane : int
        Satellites per plane S.
    raan_span_deg : float
        RAAN span over which the planes are spread, degrees in (0, 360].
    raan0_deg : float
        RAAN of plane 0, degrees.
    phasing : int
        Walker phasing factor F in [0, P_k - 1].
    """

    altitude_km: float
    inclination_deg: float
    planes: int
    sats_per_plane: int
    raan_span_deg: float = 360.0
    raan0_deg: float = 0.0
    phasing: int = 0

    @property
    def n_satellites(self):
        """Number of satellites P_k * S in the shell."""
        return self.planes * self.sats_per_plane

    @property
    def semi_major_axis_m(self):
        """Orbit radius a = R + h, m (MODEL.md section 2)."""
        return R_EARTH_M + 1e3 * self.altitude_km

    @property
    def mean_motion_rad_s(self):
        """Two-body mean motion n = sqrt(mu / a^3), rad/s (MODEL.md section 2)."""
        return math.sqrt(MU_EARTH_M3_S2 / self.semi_major_axis_m**3)

    @property
    def period_s(self):
        """Two-body orbital period 2 pi sqrt(a^3 / mu), s."""
        return 2.0 * math.pi / self.mean_motion_rad_s


def _concat(parts, dtype):
    return np.concatenate(parts).astype(dtype) if parts else np.empty(0, dtype)


def _validate_shell(shell, prefix):
    """Check every field of a Shell against the schema (``satqnet_core.schema.SHELL_FIELDS``)."""
    checked = {}
    for f in schema.SHELL_FIELDS:  # planes comes before phasing, which it bounds
        bounds = {"hi": max(0, checked["planes"] - 1)} if f.name == "phasing" else {}
        checked[f.name] = f.check(getattr(shell, f.name), f"{prefix}.{f.name}", **bounds)


def _as_shell(item, prefix):
    if isinstance(item, Shell):
        return item
    if isinstance(item, Mapping):
        unknown = sorted(set(item) - set(_SHELL_FIELDS))
        if unknown:
            raise ConfigError(f"{prefix}.{unknown[0]}", item[unknown[0]], f"one of the keys {list(_SHELL_FIELDS)}")
        for required in _SHELL_REQUIRED:
            if required not in item:
                raise ConfigError(f"{prefix}.{required}", None, "a value (required key)")
        return Shell(**item)
    raise ConfigError(prefix, item, "a Shell or a mapping with keys " + ", ".join(_SHELL_FIELDS))


class Constellation:
    """Satellites of one or more Walker shells on circular orbits (MODEL.md section 2).

    Build with :meth:`from_shells` or :meth:`from_ads`.

    Attributes
    ----------
    shells : tuple of Shell
        The shells, in satellite order.
    n_satellites : int
        Total number of satellites N_sat.
    shell_id, plane_id, slot_id : numpy.ndarray of int32, shape (n_satellites,)
        Shell index, plane index within the shell and slot index within the
        plane of each satellite; satellites are ordered shell, plane, slot.
    primary_period_s : float
        Orbital period of the first (primary) shell, s, used for phase bins
        (MODEL.md section 8). With ``j2_secular`` it is the draconic period
        2 pi / (du/dt), the period of the propagated argument of latitude.
    j2_secular : bool
        Whether the secular J2 drift is applied.
    semi_major_axis_m, inclination_rad, raan0_rad, u0_rad : numpy.ndarray, shape (n_satellites,)
        Per-satellite orbit elements at t_start.
    mean_motion_rad_s : numpy.ndarray, shape (n_satellites,)
        Two-body mean motion n = sqrt(mu / a^3), rad/s.
    raan_rate_rad_s, u_rate_rad_s : numpy.ndarray, shape (n_satellites,)
        Rates of RAAN (0 for two-body) and argument of latitude, rad/s.
    """

    def __init__(self, shells, j2_secular=False):
        self.shells = tuple(shells)
        self.j2_secular = bool(j2_secular)
        shell_id, plane_id, slot_id = [], [], []
        a, inc, raan0, u0 = [], [], [], []
        for k, sh in enumerate(self.shells):
            p_k, s_k = sh.planes, sh.sats_per_plane
            p = np.repeat(np.arange(p_k), s_k)
            s = np.tile(np.arange(s_k), p_k)
            shell_id.append(np.full(p_k * s_k, k))
            plane_id.append(p)
            slot_id.append(s)
            # Walker placement, MODEL.md section 2.
            raan0.append(np.radians(sh.raan0_deg + sh.raan_span_deg * p / p_k))
            u0.append(2.0 * np.pi * s / s_k + 2.0 * np.pi * sh.phasing * p / (p_k * s_k))
            a.append(np.full(p_k * s_k, sh.semi_major_axis_m))
            inc.append(np.full(p_k * s_k, math.radians(sh.inclination_deg)))
        self.shell_id = _concat(shell_id, np.int32)
        self.plane_id = _concat(plane_id, np.int32)
        self.slot_id = _concat(slot_id, np.int32)
        self.semi_major_axis_m = _concat(a, np.float64)
        self.inclination_rad = _concat(inc, np.float64)
        self.raan0_rad = np.mod(_concat(raan0, np.float64), 2.0 * np.pi)
        self.u0_rad = _concat(u0, np.float64)
        self.n_satellites = int(self.shell_id.size)

        n = np.sqrt(MU_EARTH_M3_S2 / self.semi_major_axis_m**3)
        self.mean_motion_rad_s = n
        if self.j2_secular:
            self.raan_rate_rad_s, self.u_rate_rad_s = _j2_secular_rates(
                n, self.semi_major_axis_m, self.inclination_rad
            )
        else:
            self.raan_rate_rad_s = np.zeros_like(n)
            self.u_rate_rad_s = n.copy()
        self._cos_i = np.cos(self.inclination_rad)
        self._sin_i = np.sin(self.inclination_rad)
        self._cos_raan0 = np.cos(self.raan0_rad)
        self._sin_raan0 = np.sin(self.raan0_rad)
        if self.n_satellites:
            first = np.flatnonzero(self.shell_id == 0)[0]
            self.primary_period_s = float(2.0 * np.pi / self.u_rate_rad_s[first])
        else:
            self.primary_period_s = float("nan")

    @classmethod
    def from_shells(cls, shells, j2_secular=False):
        """Constellation from an explicit list of shells (MODEL.md section 2).

        Parameters
        ----------
        shells : sequence of Shell or mapping
            Shells in order; a mapping uses the ``constellation.shells`` keys
            (``altitude_km, inclination_deg, planes, sats_per_plane`` required;
            ``raan_span_deg, raan0_deg, phasing`` optional).
        j2_secular : bool, optional
            Apply the secular J2 drift (beyond the paper).

        Returns
        -------
        Constellation

        Raises
        ------
        ConfigError
            Naming ``constellation.shells[k].<field>`` for an invalid value.
        """
        if isinstance(shells, (Shell, Mapping, str)) or not hasattr(shells, "__iter__"):
            raise ConfigError("constellation.shells", shells, "a non-empty list of shells")
        out = []
        for k, item in enumerate(shells):
            prefix = f"constellation.shells[{k}]"
            sh = _as_shell(item, prefix)
            _validate_shell(sh, prefix)
            out.append(sh)
        if not out:
            raise ConfigError("constellation.shells", list(shells), "a non-empty list of shells")
        j2_secular = schema.check("constellation.j2_secular", j2_secular)
        return cls(out, j2_secular=j2_secular)

    @classmethod
    def from_ads(
        cls,
        altitude_km,
        planes,
        sats_per_plane,
        polar_fraction,
        primary_inclination_deg=53.0,
        polar_inclination_deg=98.0,
        raan_span_deg=360.0,
        phasing=0,
        j2_secular=False,
    ):
        """Augmented dual shell: primary and polar shell sharing h and S (MODEL.md section 2).

        The polar shell gets floor(f_polar * P + 0.5) planes, the primary shell
        the rest. The primary shell comes first; a shell with 0 planes is
        omitted (f_polar = 0 gives the single shell SS).

        Parameters
        ----------
        altitude_km : float
            Common altitude, km (> 0).
        planes : int
            Total number of planes P (>= 1).
        sats_per_plane : int
            Satellites per plane S (>= 1).
        polar_fraction : float
            f_polar in [0, 1].
        primary_inclination_deg, polar_inclination_deg : float, optional
            Inclinations, degrees in [0, 180].
        raan_span_deg : float, optional
            RAAN span of each shell, degrees in (0, 360].
        phasing : int, optional
            Walker phasing factor F in [0, P - 1], used by both shells.
        j2_secular : bool, optional
            Apply the secular J2 drift (beyond the paper).

        Returns
        -------
        Constellation

        Raises
        ------
        ConfigError
            Naming the ``constellation.<key>`` that is invalid.
        """
        altitude_km = schema.check("constellation.altitude_km", altitude_km)
        planes = schema.check("constellation.planes", planes)
        sats_per_plane = schema.check("constellation.sats_per_plane", sats_per_plane)
        polar_fraction = schema.check("constellation.polar_fraction", polar_fraction)
        primary_inclination_deg = schema.check("constellation.primary_inclination_deg", primary_inclination_deg)
        polar_inclination_deg = schema.check("constellation.polar_inclination_deg", polar_inclination_deg)
        raan_span_deg = schema.check("constellation.raan_span_deg", raan_span_deg)
        phasing = schema.check("constellation.phasing", phasing, hi=planes - 1)
        j2_secular = schema.check("constellation.j2_secular", j2_secular)

        n_polar = int(math.floor(polar_fraction * planes + 0.5))
        n_primary = planes - n_polar
        shells = []
        for n_planes, inc in ((n_primary, primary_inclination_deg), (n_polar, polar_inclination_deg)):
            if n_planes > 0:
                shells.append(
                    Shell(
                        altitude_km=altitude_km,
                        inclination_deg=inc,
                        planes=n_planes,
                        sats_per_plane=sats_per_plane,
                        raan_span_deg=raan_span_deg,
                        raan0_deg=0.0,
                        phasing=phasing,
                    )
                )
        return cls(shells, j2_secular=j2_secular)

    def __repr__(self):
        return (
            f"Constellation(n_satellites={self.n_satellites}, shells={list(self.shells)!r}, "
            f"j2_secular={self.j2_secular})"
        )

    def positions_eci_m(self, t_rel_s):
        """ECI positions of all satellites at the given epochs (MODEL.md section 2).

        r = a [cosO cosu - sinO sinu cosi, sinO cosu + cosO sinu cosi, sinu sini]
        with u = u0 + (du/dt) t and O = O0 + (dO/dt) t.

        Parameters
        ----------
        t_rel_s : float or array_like, shape (n_t,)
            Seconds since t_start.

        Returns
        -------
        numpy.ndarray of float64, shape (n_t, n_sat, 3)
            Inertial positions, m. O(n_t * n_sat) time and memory, no Python
            loop over epochs or satellites.
        """
        t = np.atleast_1d(np.asarray(t_rel_s, dtype=np.float64))
        if t.ndim != 1:
            raise ValueError(f"t_rel_s must be a scalar or 1-D, got shape {t.shape}")
        t = t[:, None]
        u = self.u0_rad + self.u_rate_rad_s * t
        cu = np.cos(u)
        su = np.sin(u)
        if self.j2_secular:
            raan = self.raan0_rad + self.raan_rate_rad_s * t
            co = np.cos(raan)
            so = np.sin(raan)
        else:
            co = self._cos_raan0
            so = self._sin_raan0
        a = self.semi_major_axis_m
        su_a = su * a
        cu_a = cu * a
        out = np.empty(u.shape + (3,), dtype=np.float64)
        su_ci = su_a * self._cos_i
        out[..., 0] = co * cu_a - so * su_ci
        out[..., 1] = so * cu_a + co * su_ci
        out[..., 2] = su_a * self._sin_i
        return out

    def positions_ecef_m(self, t_rel_s, gmst0_rad):
        """ECEF positions at the given epochs (MODEL.md sections 1-2).

        Parameters
        ----------
        t_rel_s : float or array_like, shape (n_t,)
            Seconds since t_start.
        gmst0_rad : float
            GMST at t_start, rad (:func:`satqnet_core.earth.gmst_rad`).

        Returns
        -------
        numpy.ndarray of float64, shape (n_t, n_sat, 3)
            Earth-fixed positions, m, rotated by theta = GMST0 + omega_E t.
        """
        t = np.atleast_1d(np.asarray(t_rel_s, dtype=np.float64))
        theta = gmst0_rad + OMEGA_EARTH_RAD_S * t
        return eci_to_ecef(self.positions_eci_m(t), theta)


def _j2_secular_rates(n_rad_s, a_m, inc_rad):
    """Secular J2 rates of RAAN and argument of latitude for circular orbits.

    dO/dt = -3/2 n J2 (Re/a)^2 cos i; du/dt = dw/dt + dM/dt =
    n + 3/4 n J2 (Re/a)^2 [(5 cos^2 i - 1) + (3 cos^2 i - 1)] (first order,
    e = 0; Vallado eqs. 9-41). ``n`` is taken as the mean (Brouwer) mean
    motion sqrt(mu / a^3) of the mean semi-major axis a = R + h.
    """
    k = J2_EARTH * (R_EQUATOR_J2_M / a_m) ** 2
    c2 = np.cos(inc_rad) ** 2
    raan_rate = -1.5 * n_rad_s * k * np.cos(inc_rad)
    u_rate = n_rad_s * (1.0 + 0.75 * k * ((5.0 * c2 - 1.0) + (3.0 * c2 - 1.0)))
    return raan_rate, u_rate
