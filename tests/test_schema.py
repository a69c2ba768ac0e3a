"""The config schema: one source for defaults, checks, constructor messages and the README table."""

import math
import re
from pathlib import Path

import pytest
import yaml

from satqnet_core import schema
from satqnet_core.config import DEFAULTS, default_config_path, load_config, resolve_config
from satqnet_core.constellation import Constellation, Shell
from satqnet_core.errors import ConfigError
from satqnet_core.ground import build_stations, lattice_points
from satqnet_core.link import LINK_DEFAULTS, LinkModel

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_config_table_is_the_generated_one():
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- config table:[^\n]*-->\n(.*?)<!-- end of config table -->", text, re.S)
    assert m, "README.md lost the config table markers"
    assert m.group(1) == schema.markdown_table(), (
        "README config table differs from the schema: paste `python -m satqnet_core.schema` output")


def test_every_key_has_one_field_and_a_meaning():
    keys = [f.key for f in schema.FIELDS]
    assert len(keys) == len(set(keys))
    assert keys == [f"{s}.{k}" for s, sect in DEFAULTS.items() for k in sect]
    for f in schema.FIELDS + schema.SHELL_FIELDS + schema.CITY_FIELDS:
        assert f.meaning and f.allowed
        if f.kind in ("number", "integer") and f.lo is not None and f.hi is not None:
            assert f.lo < f.hi


def test_defaults_are_the_baseline_and_the_papers_link_values():
    # Pinned literally: the schema must not move a default (bit-identical baseline).
    assert LINK_DEFAULTS == {"aperture_radius_m": 0.5, "beam_waist_m": 0.10, "wavelength_nm": 810.0,
                             "zenith_transmission": 0.8, "source_rate_hz": 1.0e8, "min_rate_hz": 1.0,
                             "max_zenith_deg": 57.0}
    assert DEFAULTS["link"] == LINK_DEFAULTS
    baseline = yaml.safe_load(default_config_path().read_text())
    for sect, keys in baseline.items():
        for key, value in keys.items():
            assert DEFAULTS[sect][key] == value, f"{sect}.{key}"
    assert resolve_config({}) == load_config()


def test_every_default_passes_its_own_check():
    for f in schema.FIELDS:
        if f.kind in ("number", "integer", "bool", "choice", "numbers", "subset"):
            assert f.check(f.default) == f.default, f.key


@pytest.mark.parametrize("f", [f for f in schema.FIELDS if f.kind in ("number", "integer")], ids=lambda f: f.key)
def test_out_of_range_numbers_are_refused_in_the_same_words_everywhere(f):
    bad = f.lo - 1 if f.lo is not None else (f.hi + 1 if f.hi is not None else None)
    if f.key == "constellation.phasing":
        bad = 120  # planes = 120 bounds it to [0, 119]
    assert bad is not None
    with pytest.raises(ConfigError) as info:
        load_config(overrides=[f"{f.key}={bad!r}"])
    assert info.value.key == f.key and info.value.value == bad
    if f.key != "constellation.phasing":
        assert info.value.allowed.startswith(schema.range_text(f.lo, f.hi, f.lo_open, f.hi_open,
                                                               f.kind == "integer"))
    for value in (math.nan, math.inf, "x", True, [1]):
        with pytest.raises(ConfigError) as info:
            f.check(value)
        assert info.value.key == f.key


def _constructor_error(key, value):
    """The ConfigError a domain constructor raises for ``key = value``."""
    sect, name = key.split(".")
    with pytest.raises(ConfigError) as info:
        if sect == "link":
            LinkModel.from_config({name: value})
        elif sect == "ground" and name in ("alpha", "d_eq_km", "row_spacing_deg", "min_spacing_km"):
            lattice_points(**{"alpha": 0.8, name: value})
        elif sect == "ground":
            build_stations(0.8, **{"land": "none", name: value})
        else:
            args = dict(altitude_km=550.0, planes=12, sats_per_plane=4, polar_fraction=0.1)
            args[name] = value
            Constellation.from_ads(**args)
    return info.value


CONSTRUCTOR_CASES = [
    ("link.wavelength_nm", 1e-320), ("link.beam_waist_m", 1e308), ("link.max_zenith_deg", 90.0),
    ("link.zenith_transmission", 0.0), ("link.source_rate_hz", -1.0), ("link.aperture_radius_m", math.nan),
    ("ground.alpha", 2.5), ("ground.d_eq_km", 0.0), ("ground.row_spacing_deg", 91.0),
    ("ground.min_spacing_km", -1.0), ("ground.snap_radius_km", 1e9), ("ground.land", "drop"),
    ("constellation.altitude_km", 1e308), ("constellation.planes", 0), ("constellation.polar_fraction", 1.5),
    ("constellation.primary_inclination_deg", 181.0), ("constellation.raan_span_deg", 0.0),
    ("constellation.j2_secular", "yes"),
]


@pytest.mark.parametrize("key, value", CONSTRUCTOR_CASES)
def test_constructors_and_config_give_the_same_message(key, value):
    from_constructor = _constructor_error(key, value)
    with pytest.raises(ConfigError) as info:
        resolve_config({key.split(".")[0]: {key.split(".")[1]: value}})
    assert (from_constructor.key, from_constructor.allowed) == (info.value.key, info.value.allowed)
    assert str(from_constructor) == str(info.value)
    assert str(info.value).startswith(f"{key} = ") and "is invalid: allowed " in str(info.value)


def test_shell_fields_share_the_shorthand_ranges():
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([Shell(1e308, 53, 4, 4)])
    assert info.value.key == "constellation.shells[0].altitude_km"
    assert info.value.allowed == schema.field("constellation.altitude_km").allowed
    with pytest.raises(ConfigError) as info:
        Constellation.from_shells([Shell(550, 53, 4, 4, phasing=4)])
    assert info.value.allowed == "an integer in [0, 3]"
    with pytest.raises(ConfigError) as info:
        resolve_config({"constellation": {"shells": [{"altitude_km": 550, "inclination_deg": 53, "planes": 4,
                                                      "sats_per_plane": 4, "phasing": 4}]}})
    assert info.value.key == "constellation.shells[0].phasing" and info.value.allowed == "an integer in [0, 3]"


def test_check_number_accepts_numpy_and_exponent_strings():
    import numpy as np

    assert schema.check("link.wavelength_nm", np.float32(810.0)) == 810.0
    assert schema.check("constellation.planes", np.int64(12)) == 12
    planes = schema.check("constellation.planes", 12.0)
    assert planes == 12 and isinstance(planes, int)
    assert schema.check("link.source_rate_hz", "1e8") == 1e8
    with pytest.raises(ConfigError):
        schema.check("link.source_rate_hz", 10**400)  # an int too large for a float
    with pytest.raises(ConfigError):
        schema.check("constellation.j2_secular", 1)
