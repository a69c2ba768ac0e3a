"""The declarative schema of the run config (MODEL.md section 11).

One :class:`Field` per config key holds its kind, default, bounds, unit and
meaning. The schema feeds the defaults (:data:`satqnet_core.config.DEFAULTS`,
:data:`satqnet_core.link.LINK_DEFAULTS`), the validation in
:func:`satqnet_core.config.resolve_config`, the checks of the domain
constructors (``Constellation.from_ads``, ``build_stations``,
``LinkModel.from_config``, ``load_cities``) and the README's config table
(:func:`markdown_table`, kept equal to the README by a test). Every refusal
is one :class:`~satqnet_core.errors.ConfigError` of the same form: the key,
the value and the allowed range.

Bounds are physical, not only "> 0": they refuse values for which the model
has no meaning or the arithmetic under- or overflows (a 1e-320 nm wavelength,
a 1e308 m beam waist), before any work starts.

``python -m satqnet_core.schema`` prints the Markdown table.
"""

import dataclasses
import math
import numbers
import re
import sys

import numpy as np

from .errors import ConfigError

__all__ = [
    "Field",
    "FIELDS",
    "SHELL_FIELDS",
    "CITY_FIELDS",
    "field",
    "section_defaults",
    "defaults",
    "check",
    "check_number",
    "check_regions",
    "range_text",
    "markdown_table",
]

# PyYAML (YAML 1.1) reads 1e-9 or 1.0e8 as strings; such a string is a number here.
_EXP_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")

# With R = 6371 km (earth.R_EARTH_M, MODEL.md section 2), rounded down:
_CIRCUMFERENCE_KM = 40030.0  # 2 pi R: no lattice spacing is longer
_HALF_CIRCUMFERENCE_KM = 20015.0  # pi R: the largest great-circle distance


@dataclasses.dataclass(frozen=True)
class Field:
    """One config key: what it holds and what it means.

    Parameters
    ----------
    key : str
        Dotted key, ``section.name``.
    kind : str
        ``number`` (float), ``integer``, ``bool``, ``choice``, ``instant``
        (ISO 8601 UTC), ``path``, ``numbers`` (a list of numbers within the
        bounds), ``subset`` (a list drawn from ``choices``), ``shells`` or
        ``regions``.
    default : object
        The default (``None`` where the key is optional).
    meaning : str
        One line for the README table.
    unit : str
        Unit of the value (empty for dimensionless values).
    lo, hi : float, optional
        Bounds of a number (of each item of a ``numbers`` list).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    choices : tuple of str
        Allowed values of a ``choice`` or ``subset``.
    note : str
        Extra condition in words, added to the allowed text (e.g. a
        multiple of ``time.step_s``); checked in ``config.resolve_config``.
    allowed_text : str, optional
        What is allowed, where it is not a range or a choice.
    """

    key: str
    kind: str
    default: object
    meaning: str
    unit: str = ""
    lo: float = None
    hi: float = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    note: str = ""
    allowed_text: str = None

    @property
    def section(self):
        return self.key.split(".", 1)[0]

    @property
    def name(self):
        return self.key.split(".", 1)[1]

    @property
    def allowed(self):
        """What is allowed, in the words of the error messages."""
        if self.allowed_text is not None:
            return self.allowed_text
        if self.kind in ("number", "integer"):
            text = range_text(self.lo, self.hi, self.lo_open, self.hi_open, self.kind == "integer")
        elif self.kind == "numbers":
            text = "a non-empty list, each " + range_text(self.lo, self.hi, self.lo_open, self.hi_open, False)
        elif self.kind == "choice":
            text = " | ".join(self.choices)
        elif self.kind == "subset":
            text = "a non-empty list drawn from " + ", ".join(self.choices)
        elif self.kind == "bool":
            text = "true | false"
        else:
            raise ValueError(f"{self.key}: kind {self.kind} needs allowed_text")
        return f"{text}, {self.note}" if self.note else text

    def check(self, value, key=None, lo=None, hi=None):
        """The value, coerced (float, int, bool, str), or a ConfigError.

        ``key`` replaces the key in the message (``constellation.shells[1].planes``);
        ``lo``/``hi`` replace a bound that depends on another key (phasing).
        """
        key = key or self.key
        if self.kind in ("number", "integer"):
            return check_number(key, value, self.lo if lo is None else lo, self.hi if hi is None else hi,
                                self.lo_open, self.hi_open, integer=self.kind == "integer",
                                suffix=self.note)
        if self.kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigError(key, value, self.allowed)
            return bool(value)
        if self.kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise ConfigError(key, value, self.allowed)
            return value
        if self.kind == "numbers":
            if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or len(value) == 0:
                raise ConfigError(key, value, self.allowed)
            item = range_text(self.lo, self.hi, self.lo_open, self.hi_open, False)
            return [check_number(f"{key}[{i}]", v, self.lo, self.hi, self.lo_open, self.hi_open,
                                 suffix=self.note, text=item) for i, v in enumerate(value)]
        if self.kind == "subset":
            if (isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or len(value) == 0
                    or any(not isinstance(v, str) or v not in self.choices for v in value)):
                raise ConfigError(key, value, self.allowed)
            return [c for c in self.choices if c in value]
        if self.kind == "regions":
            return check_regions(value, key)
        raise ValueError(f"{self.key}: kind {self.kind} is checked in config.resolve_config")


def range_text(lo, hi, lo_open=False, hi_open=False, integer=False):
    """``"a number in (0, 90)"``, ``"an integer >= 1"``, ... (the messages' wording)."""
    kind = "an integer" if integer else "a number"
    if lo is not None and hi is not None:
        return f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{kind} {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{kind} {'<' if hi_open else '<='} {hi:g}"
    return kind


def check_number(key, value, lo=None, hi=None, lo_open=False, hi_open=False, integer=False,
                 suffix="", text=None):
    """A finite number within [lo, hi] (bounds optionally open), or a ConfigError.

    Accepts Python and numpy numbers (not bools) and strings in exponent
    spelling (``"1e-9"``). Returns a float, or an int for ``integer=True``
    (an integral float such as ``1e3`` counts as an integer).
    """
    allowed = text or range_text(lo, hi, lo_open, hi_open, integer)
    if suffix:
        allowed = f"{allowed}, {suffix}"
    v = value
    if isinstance(v, str) and len(v) < 64 and _EXP_NUMBER.fullmatch(v.strip()):
        v = float(v)
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise ConfigError(key, value, allowed)
    try:
        f = float(v)
    except (OverflowError, ValueError):  # an int too large for a float
        raise ConfigError(key, value, allowed) from None
    if not math.isfinite(f):
        raise ConfigError(key, value, allowed)
    if integer:
        if isinstance(v, numbers.Integral):
            out = int(v)
        elif f.is_integer():
            out = int(f)
        else:
            raise ConfigError(key, value, allowed)
    else:
        out = f
    if lo is not None and (out < lo or (lo_open and out == lo)):
        raise ConfigError(key, value, allowed)
    if hi is not None and (out > hi or (hi_open and out == hi)):
        raise ConfigError(key, value, allowed)
    return out


_REGIONS_TEXT = "null or a non-empty list of [lat_min, lat_max, lon_min, lon_max]"
_BOX_TEXT = "[lat_min, lat_max, lon_min, lon_max] in degrees"
_BOX_RANGE = "-90 <= lat_min < lat_max <= 90 and -180 <= lon_min < lon_max <= 180"


def check_regions(regions, key="ground.regions"):
    """``ground.regions`` as a list of ``[lat_min, lat_max, lon_min, lon_max]`` floats (or None)."""
    if regions is None:
        return None
    if isinstance(regions, (str, bytes, dict)) or not hasattr(regions, "__len__") or len(regions) == 0:
        raise ConfigError(key, regions, _REGIONS_TEXT)
    boxes = []
    for i, box in enumerate(regions):
        name = f"{key}[{i}]"
        if isinstance(box, (str, bytes, dict)) or not hasattr(box, "__len__") or len(box) != 4:
            raise ConfigError(name, box, _BOX_TEXT)
        try:
            la0, la1, lo0, lo1 = (check_number(name, x) for x in box)
        except ConfigError:
            raise ConfigError(name, box, _BOX_TEXT) from None
        if not (-90.0 <= la0 < la1 <= 90.0 and -180.0 <= lo0 < lo1 <= 180.0):
            raise ConfigError(name, box, _BOX_RANGE)
        boxes.append([la0, la1, lo0, lo1])
    return boxes


# MODEL.md section 11, in the order of config/baseline.yaml (the order of DEFAULTS).
FIELDS = (
    Field("time.start_utc", "instant", "2026-01-01T00:00:00Z", "t_start",
          allowed_text='an ISO 8601 UTC instant such as "2026-01-01T00:00:00Z"'),
    Field("time.step_s", "number", 1.0, "shard length dt", "s", 1e-3, 86400.0),
    Field("time.horizon_s", "number", 14400.0, "trace length (K = horizon/step epochs)", "s", 0.0, 1e9,
          lo_open=True, note="a multiple of time.step_s"),
    Field("constellation.altitude_km", "number", 550.0, "ADS shorthand: common altitude (above the Karman line)",
          "km", 100.0, 1e5),
    Field("constellation.planes", "integer", 120, "total planes P", "", 1),
    Field("constellation.sats_per_plane", "integer", 21, "satellites per plane S", "", 1),
    Field("constellation.polar_fraction", "number", 0.1,
          "polar planes = floor(f*P + 0.5); 0 is the single shell", "", 0.0, 1.0),
    Field("constellation.primary_inclination_deg", "number", 53.0, "primary shell", "deg", 0.0, 180.0),
    Field("constellation.polar_inclination_deg", "number", 98.0, "polar shell", "deg", 0.0, 180.0),
    Field("constellation.raan_span_deg", "number", 360.0, "Walker RAAN span", "deg", 0.0, 360.0, lo_open=True),
    Field("constellation.phasing", "integer", 0, "Walker phasing F", "", 0, None,
          allowed_text="an integer in [0, P-1]"),
    Field("constellation.shells", "shells", None,
          "explicit shells; replaces the shorthand (then the shorthand keys must be unset)",
          allowed_text="null or a non-empty list of {altitude_km, inclination_deg, planes, sats_per_plane, "
                       "raan_span_deg, raan0_deg, phasing} (ranges as the shorthand keys)"),
    Field("constellation.j2_secular", "bool", False, "secular J2 drift (beyond the paper)"),
    Field("ground.alpha", "number", 0.8, "lattice anisotropy", "", -1.0, 2.0),
    Field("ground.d_eq_km", "number", 400.0, "equatorial East-West spacing", "km", 0.0, _CIRCUMFERENCE_KM,
          lo_open=True),
    Field("ground.row_spacing_deg", "number", 3.6, "latitude between rows", "deg", 0.0, 90.0, lo_open=True),
    Field("ground.min_spacing_km", "number", 50.0, "floor of the East-West spacing", "km", 0.0, _CIRCUMFERENCE_KM),
    Field("ground.land", "choice", "snap", "land handling", choices=("snap", "none")),
    Field("ground.snap_radius_km", "number", 100.0, "largest snapping move", "km", 0.0, _HALF_CIRCUMFERENCE_KM),
    Field("ground.regions", "regions", None, "keep lattice points in any box", "deg",
          allowed_text=_REGIONS_TEXT + " (" + _BOX_RANGE + ")"),
    Field("traffic.cities", "path", "config/traffic_matrix.csv", "the traffic matrix",
          allowed_text="a path to a UTF-8 CSV file with columns name,country,lat,lon,group"),
    Field("link.aperture_radius_m", "number", 0.5, "receiver aperture radius a_R", "m", 1e-4, 100.0),
    Field("link.beam_waist_m", "number", 0.10, "beam waist w0", "m", 1e-4, 100.0),
    Field("link.wavelength_nm", "number", 810.0, "wavelength lambda (UV to far infrared)", "nm", 100.0, 1e5),
    Field("link.zenith_transmission", "number", 0.8, "atmospheric transmission at zenith eta_zen", "",
          0.0, 1.0, lo_open=True),
    Field("link.source_rate_hz", "number", 1.0e8, "pair source rate R_s", "1/s", 0.0, 1e15, lo_open=True),
    Field("link.min_rate_hz", "number", 1.0, "R_min feasibility cut", "1/s", 0.0, 1e15),
    Field("link.max_zenith_deg", "number", 57.0, "zenith cutoff z_max", "deg", 0.0, 90.0,
          lo_open=True, hi_open=True),
    Field("service.policy", "choice", "mpc", "bipartite or hub-spoke-ring", choices=("bpc", "mpc")),
    Field("service.terminals", "integer", 7, "terminals per satellite T", "", 2),
    Field("service.neighborhood", "choice", "satellite_nearest", "how the service set is chosen",
          choices=("satellite_nearest", "hub_nearest")),
    Field("analysis.thresholds", "numbers", [0.5, 0.6, 0.7, 0.8, 0.9, 1.0], "theta", "", 0.0, 1.0, lo_open=True),
    Field("analysis.windows_s", "numbers", [1, 10, 60, 3600, 14400], "memory windows W", "s", 0.0, None,
          lo_open=True, allowed_text="a non-empty list, each a positive multiple of time.step_s, <= time.horizon_s"),
    Field("analysis.criteria", "subset", ["city", "lcc"], "connectivity criteria", choices=("city", "lcc")),
    Field("analysis.tau_method", "choice", "ips", "tau_int estimator (M9)", choices=("ips", "geyer")),
    Field("analysis.phase_bins", "integer", 12, "phase bins for down runs", "", 1),
)

# constellation.shells[k]: the shorthand's ranges; None = required.
_SHORTHAND = {f.key: f for f in FIELDS}
SHELL_FIELDS = (
    dataclasses.replace(_SHORTHAND["constellation.altitude_km"], key="shell.altitude_km", default=None),
    Field("shell.inclination_deg", "number", None, "inclination", "deg", 0.0, 180.0),
    dataclasses.replace(_SHORTHAND["constellation.planes"], key="shell.planes", default=None),
    dataclasses.replace(_SHORTHAND["constellation.sats_per_plane"], key="shell.sats_per_plane", default=None),
    dataclasses.replace(_SHORTHAND["constellation.raan_span_deg"], key="shell.raan_span_deg"),
    Field("shell.raan0_deg", "number", 0.0, "RAAN of plane 0", "deg", -360.0, 360.0),
    dataclasses.replace(_SHORTHAND["constellation.phasing"], key="shell.phasing"),
)

# The columns of the traffic-matrix CSV (traffic.cities) that hold numbers.
CITY_FIELDS = (
    Field("city.lat", "number", None, "latitude", "deg", -90.0, 90.0),
    Field("city.lon", "number", None, "longitude", "deg", -180.0, 180.0),
)

_BY_KEY = {f.key: f for f in FIELDS + SHELL_FIELDS + CITY_FIELDS}


def field(key):
    """The :class:`Field` of a dotted key (``link.beam_waist_m``, ``shell.planes``, ``city.lat``)."""
    return _BY_KEY[key]


def check(key, value, name=None, **bounds):
    """Check ``value`` against the field ``key``; ``name`` is the key shown in the message."""
    return _BY_KEY[key].check(value, key=name, **bounds)


def section_defaults(section):
    """``{name: default}`` of one section, in schema order (a fresh dict)."""
    return {f.name: _copy(f.default) for f in FIELDS if f.section == section}


def defaults():
    """``{section: {name: default}}`` of every key, in schema order."""
    out = {}
    for f in FIELDS:
        out.setdefault(f.section, {})[f.name] = _copy(f.default)
    return out


def _copy(value):
    return list(value) if isinstance(value, list) else value


def _default_text(f):
    v = f.default
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'`"{v}"`' if f.kind == "instant" else f"`{v}`" if f.kind == "path" else v
    if isinstance(v, list):
        return "[" + ", ".join(_default_text(dataclasses.replace(f, default=x)) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def markdown_table():
    """The README's config table (key, default, unit, allowed, meaning), from :data:`FIELDS`."""
    lines = ["| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for f in FIELDS:
        allowed = f.allowed.replace("|", "\\|").replace("time.step_s", "`time.step_s`")
        allowed = allowed.replace("time.horizon_s", "`time.horizon_s`")
        lines.append(f"| `{f.key}` | {_default_text(f)} | {f.unit} | {allowed} | {f.meaning} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown_table())
