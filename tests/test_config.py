"""Config schema: defaults, overrides, hash, and one clear error per bad input."""

import pytest
import yaml

from satqnet_core.config import (
    DEFAULTS,
    apply_overrides,
    config_hash,
    default_config_path,
    load_config,
    n_epochs,
    n_satellites,
    resolve_config,
    window_epochs,
)
from satqnet_core.errors import ConfigError


def test_baseline_is_the_papers_operating_point():
    cfg = load_config()
    c = cfg["constellation"]
    assert (c["altitude_km"], c["planes"], c["sats_per_plane"], c["polar_fraction"]) == (550, 120, 21, 0.1)
    assert (c["primary_inclination_deg"], c["polar_inclination_deg"]) == (53, 98)
    assert cfg["ground"]["alpha"] == 0.8 and cfg["ground"]["d_eq_km"] == 400
    assert cfg["ground"]["land"] == "snap" and cfg["ground"]["snap_radius_km"] == 100
    assert cfg["service"] == {"policy": "mpc", "terminals": 7, "neighborhood": "satellite_nearest"}
    assert cfg["link"]["max_zenith_deg"] == 57
    assert n_epochs(cfg) == 14400 and n_satellites(cfg) == 2520
    assert window_epochs(cfg) == [1, 10, 60, 3600, 14400]
    assert default_config_path().name == "baseline.yaml"


def test_empty_config_fills_every_default():
    cfg = resolve_config({})
    for sect, keys in DEFAULTS.items():
        for k in keys:
            if sect == "constellation" and k == "shells":
                continue
            assert k in cfg[sect]


def test_overrides_parse_yaml_values_and_change_the_hash():
    base = load_config()
    cfg = load_config(overrides=["time.horizon_s=600", "analysis.windows_s=[1, 60]", "service.policy=bpc",
                                 "analysis.thresholds=[0.5, 1.0]"])
    assert cfg["time"]["horizon_s"] == 600.0 and cfg["service"]["policy"] == "bpc"
    assert cfg["analysis"]["thresholds"] == [0.5, 1.0]
    assert config_hash(cfg) != config_hash(base)
    assert config_hash(load_config()) == config_hash(base)


def test_explicit_shells_replace_the_shorthand(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"constellation": {"shells": [
        {"altitude_km": 550, "inclination_deg": 53, "planes": 10, "sats_per_plane": 5},
        {"altitude_km": 1200, "inclination_deg": 98, "planes": 2, "sats_per_plane": 5, "phasing": 1}]}}))
    cfg = load_config(p)
    assert n_satellites(cfg) == 60
    assert "planes" not in cfg["constellation"]
    assert cfg["constellation"]["shells"][0]["raan_span_deg"] == 360.0


BAD = [
    ("constellation.altitude_km=-5", "constellation.altitude_km", "[100, 100000]"),
    ("constellation.primary_inclination_deg=190", "constellation.primary_inclination_deg", "[0, 180]"),
    ("constellation.polar_fraction=1.5", "constellation.polar_fraction", "[0, 1]"),
    ("constellation.planes=0", "constellation.planes", ">= 1"),
    ("constellation.sats_per_plane=2.5", "constellation.sats_per_plane", "integer"),
    ("constellation.warp=9", "constellation.warp", "known key"),
    ("ground.alpha=3", "ground.alpha", "[-1, 2]"),
    ("ground.land=sea", "ground.land", "snap | none"),
    ("analysis.thresholds=[0.5, 1.2]", "analysis.thresholds[1]", "(0, 1]"),
    ("analysis.thresholds=[0]", "analysis.thresholds[0]", "(0, 1]"),
    ("analysis.windows_s=[1.5]", "analysis.windows_s[0]", "multiple of time.step_s"),
    ("analysis.windows_s=[100000]", "analysis.windows_s[0]", "<= time.horizon_s"),
    ("service.terminals=1", "service.terminals", ">= 2"),
    ("service.policy=star", "service.policy", "bpc | mpc"),
    ("service.neighborhood=any", "service.neighborhood", "satellite_nearest | hub_nearest"),
    ("analysis.tau_method=batch", "analysis.tau_method", "ips | geyer"),
    ("time.horizon_s=10.5", "time.horizon_s", "multiple of time.step_s"),
    ("time.start_utc=yesterday", "time.start_utc", "ISO 8601"),
    ("link.zenith_transmission=1.5", "link.zenith_transmission", "(0, 1]"),
    ("link.max_zenith_deg=90", "link.max_zenith_deg", "(0, 90)"),
    ("traffic.cities=nowhere.csv", "traffic.cities", "existing CSV"),
    ("bogus.key=1", "bogus", "known key"),
]


@pytest.mark.parametrize("override,key,allowed", BAD)
def test_bad_input_names_key_value_and_range(override, key, allowed):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == key
    assert allowed in err.value.allowed
    assert key in str(err.value)


def test_malformed_override_and_missing_file():
    with pytest.raises(ConfigError, match="--set"):
        apply_overrides({}, ["no_equals_sign"])
    with pytest.raises(ConfigError, match="--config"):
        load_config("/nonexistent/run.yaml")
