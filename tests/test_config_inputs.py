"""Bad config inputs end in one ConfigError line and exit status 2, never a traceback (issue 15).

The regression corpus names each input the issue found ending in a
traceback, an error after the whole simulation or a silent acceptance; the
hypothesis test generates several hundred more bad ``--set`` vectors and
config files. The CLI's ``main`` is called in-process to keep this fast.
"""

import contextlib
import io
import json
import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satqnet_core import cli, schema
from satqnet_core.config import apply_overrides, load_config, parse_value
from satqnet_core.errors import ConfigError
from satqnet_core.traffic import load_cities

HEADER = "name,country,lat,lon,group\n"
ROW = "A,AA,1.0,2.0,financial\n"
# A tiny valid config: should a "bad" input ever pass, the run would cost seconds, not hours.
SMALL = {"time": {"horizon_s": 4}, "analysis": {"windows_s": [1, 2]},
         "constellation": {"planes": 4, "sats_per_plane": 4},
         "ground": {"land": "none", "d_eq_km": 3000, "row_spacing_deg": 30}}


@pytest.fixture(scope="module")
def small_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    path.write_text(yaml.safe_dump(SMALL))
    return path


def _cli(argv):
    """rc, stderr of ``satqnet <argv>`` run in this process."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = cli.main(argv)
    return rc, err.getvalue()


def _one_line_error(rc, err, command="run"):
    assert rc == 2, err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"satqnet {command}: error: ") and " is invalid: allowed " in err, err
    assert "Traceback" not in err
    return err


def _run(small_config, tmp_path, *sets, config=None):
    argv = ["run", "--config", str(config or small_config), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]
    for s in sets:
        argv += ["--set", s]
    rc, err = _cli(argv)
    assert not (tmp_path / "out").exists()
    return _one_line_error(rc, err)


# (override, key in the message, words of the allowed range)
SET_CASES = [
    ("analysis.windows_s=[.nan]", "analysis.windows_s[0]", "multiple of time.step_s"),
    ("analysis.windows_s=[.inf]", "analysis.windows_s[0]", "<= time.horizon_s"),
    ("analysis.windows_s=[-.inf]", "analysis.windows_s[0]", "positive multiple"),
    ("analysis.thresholds=[.nan]", "analysis.thresholds[0]", "(0, 1]"),
    ("link.wavelength_nm=1e-320", "link.wavelength_nm", "[100, 100000]"),
    ("link.beam_waist_m=1e-320", "link.beam_waist_m", "[0.0001, 100]"),
    ("link.beam_waist_m=1e308", "link.beam_waist_m", "[0.0001, 100]"),
    ("link.aperture_radius_m=1e308", "link.aperture_radius_m", "[0.0001, 100]"),
    ("link.source_rate_hz=1e308", "link.source_rate_hz", "(0, 1e+15]"),
    ("time.step_s=1e-320", "time.step_s", "[0.001, 86400]"),
    ("time.horizon_s=1e308", "time.horizon_s", "(0, 1e+09]"),
    ("constellation.altitude_km=1e308", "constellation.altitude_km", "[100, 100000]"),
    ("constellation.altitude_km=1e-320", "constellation.altitude_km", "[100, 100000]"),
    ("ground.d_eq_km=1e308", "ground.d_eq_km", "(0, 40030]"),
    ("link.wavelength_nm=1" + "0" * 400, "link.wavelength_nm", "[100, 100000]"),  # int beyond float
    ("constellation.planes=.inf", "constellation.planes", "integer"),
    ("ground.regions=[[0, 10, 0, .nan]]", "ground.regions[0]", "lat_min"),
    ("ground.regions=[[0, 10, 0, 1" + "0" * 400 + "]]", "ground.regions[0]", "lat_min"),
    ("time.start_utc=99999-01-01T00:00:00Z", "time.start_utc", "ISO 8601"),
    ("time.start_utc=2026-13-01T00:00:00Z", "time.start_utc", "ISO 8601"),  # YAML timestamp, month 13
    ("constellation.planes=1" + "0" * 5000, "constellation.planes", "integer"),  # beyond int() digits
    ("traffic.cities=" + "x" * 5000 + ".csv", "traffic.cities", "existing CSV"),
    ("traffic.cities=a\x00b.csv", "traffic.cities", "CSV"),
]


@pytest.mark.parametrize("override, key, allowed", SET_CASES)
def test_set_regressions(small_config, tmp_path, override, key, allowed):
    err = _run(small_config, tmp_path, override)
    assert f"error: {key} = " in err and allowed in err


def test_nan_window_in_grid_and_sweep(small_config, tmp_path):
    rc, err = _cli(["grid", "--config", str(small_config), "--out", str(tmp_path / "g.csv"),
                    "--set", "analysis.windows_s=[.inf]"])
    assert "analysis.windows_s[0]" in _one_line_error(rc, err, "grid")
    sweep = tmp_path / "s.yaml"
    sweep.write_text(f"base: {small_config}\naxes:\n  analysis.windows_s: [[1], [.nan]]\n")
    rc, err = _cli(["sweep", str(sweep), "--out", str(tmp_path / "sw"), "--quiet"])
    assert "analysis.windows_s" in _one_line_error(rc, err, "sweep")


def test_deep_set_path_and_value(small_config, tmp_path):
    err = _run(small_config, tmp_path, "time." + ".".join(["a"] * 2000) + "=1")
    assert "error: --set = " in err and "section.key=value" in err and len(err) < 600
    err = _run(small_config, tmp_path, "ground.regions=" + "[" * 2000 + "]" * 2000)
    assert "nested at most" in err and len(err) < 600
    err = _run(small_config, tmp_path, "ground.regions=" + "{a: " * 2000 + "1" + "}" * 2000)
    assert "nested at most" in err


@pytest.mark.parametrize("text", ["1e-9", "1E-9", "1e9", "1.5e3", ".5e-3", "-2e-1", "1.0e8", "1.0e+8"])
def test_exponent_spellings_are_numbers_everywhere(tmp_path, text):
    value = float(text)
    assert parse_value(text) == value and isinstance(parse_value(text), float)
    assert parse_value(f"[{text}]") == [value]
    assert parse_value(json.dumps([value])) == [value]  # the JSON the ROS nodes pass
    cfg = apply_overrides({}, [f"analysis.thresholds=[{text}]"])
    assert cfg["analysis"]["thresholds"] == [value]
    path = tmp_path / "c.yaml"
    path.write_text(f"link:\n  source_rate_hz: {text}\n")
    if value > 0:
        assert load_config(path)["link"]["source_rate_hz"] == value
    if 0 < value <= 1:
        assert load_config(overrides=[f"analysis.thresholds=[{text}]"])["analysis"]["thresholds"] == [value]


def test_exponent_threshold_through_the_cli_and_ros_json():
    cfg = load_config(overrides=["analysis.thresholds=[1e-9, 1]"])
    assert cfg["analysis"]["thresholds"] == [1e-9, 1.0]
    # satqnet_ros.common.config_overrides writes each parameter as name=json.dumps(value)
    cfg = load_config(overrides=[f"analysis.thresholds={json.dumps([1e-9, 0.5])}",
                                 f"link.min_rate_hz={json.dumps(1e-3)}"])
    assert cfg["analysis"]["thresholds"] == [1e-9, 0.5] and cfg["link"]["min_rate_hz"] == 1e-3


@pytest.mark.parametrize("content, words", [
    ("caf\xe9: 1\n".encode("latin-1"), "UTF-8"),
    (b"time:\n  step_s: 1\n\xff\xfe\x00\x01binary", "UTF-8"),
    (bytes(range(256)), "UTF-8"),
    (b"time: {step_s: 1}\x00\x01\x02", "valid YAML"),
    (b"time:\n  step_s: 1\n  step_s: 2\n", "first given on line 2"),
    (b"time:\n  step_s: 1\ntime:\n  horizon_s: 4\n", "first given on line 1"),
    (b"ground:\n  regions: [[0, 10, 0, 10]]\n  land: none\n  land: snap\n", "first given on line 3"),
    (b"time: [unclosed\n", "valid YAML (line 2"),
    (b"time:\n  start_utc: 2026-13-01T00:00:00Z\n", "no value can be built"),
    (b"- a list\n", "a YAML mapping of sections"),
])
def test_bad_config_files(tmp_path, small_config, content, words):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    err = _run(small_config, tmp_path, config=path)
    assert words in err


def test_duplicate_key_names_the_key_and_both_lines(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("time:\n  step_s: 1\n  horizon_s: 4\n  step_s: 2\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == "time.step_s"
    assert "line 4" in info.value.value and "line 2" in info.value.allowed
    with pytest.raises(ConfigError) as info:
        apply_overrides({}, ["ground.regions={a: 1, a: 2}"])
    assert info.value.key == "a"


def _cities(tmp_path, data):
    path = tmp_path / "cities.csv"
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("data, key, words", [
    ((HEADER + "Z\xfcrich,CH,47.4,8.5,financial\n").encode("latin-1"), "traffic.cities", "UTF-8"),
    (bytes(range(256)) * 4, "traffic.cities", "UTF-8"),
    ((HEADER + "A" * 200_000 + ",AA,1,2,financial\n").encode(), "traffic.cities[row 2]", "field larger"),
    ((HEADER + '"' + "A" * 200_000 + '",AA,1,2,financial\n').encode(), "traffic.cities[row 2]", "field larger"),
    ((HEADER + "A" * 1000 + ",AA,1,2,financial\n").encode(), "traffic.cities[row 2].name", "at most 200"),
    ((HEADER + "Ba\x00d,AA,1,2,financial\n").encode(), "traffic.cities[row 2].name", "control characters"),
    ((HEADER + '"Two\nlines",AA,1,2,financial\n').encode(), "traffic.cities[row 3].name", "control characters"),
    ((HEADER + "A,A\x00,1,2,financial\n").encode(), "traffic.cities[row 2].country", "control characters"),
    ((HEADER + "A,AA,1e999,2,financial\n").encode(), "traffic.cities[row 2].lat", "[-90, 90]"),
])
def test_bad_cities_files(tmp_path, small_config, data, key, words):
    path = _cities(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_cities(path)
    assert info.value.key == key and words in str(info.value)
    assert "\n" not in str(info.value) and len(str(info.value)) < 600
    # and through the CLI: the file is read while the scenario is built, before any epoch
    err = _run(small_config, tmp_path, f"traffic.cities={path}")
    assert key in err


def test_cities_with_a_bom_and_utf8_names_still_load(tmp_path):
    path = _cities(tmp_path, ("\ufeff" + HEADER + "Z\xfcrich,CH,47.4,8.5,financial\n").encode("utf-8"))
    assert load_cities(path).name.tolist() == ["Z\xfcrich"]


# --------------------------------------------------------------------------
# Generated bad inputs


_NUMERIC = [f for f in schema.FIELDS if f.kind in ("number", "integer")]
_CHOICES = [f for f in schema.FIELDS if f.kind == "choice"]
_LISTS = [f for f in schema.FIELDS if f.kind in ("numbers", "subset")]


def _yaml_number(x):
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    return repr(x)


@st.composite
def _bad_number(draw):
    """A numeric key and a value outside its range (or not a number at all)."""
    f = draw(st.sampled_from(_NUMERIC))
    options = [st.sampled_from([".nan", ".inf", "-.inf", "true", "null", "abc", "[1]", "{a: 1}", "'1'",
                                "1" + "0" * 400, "-1" + "0" * 400, "1e400", "0x", "\"\\0\""])]
    if f.lo is not None:
        below = st.floats(max_value=f.lo, exclude_max=not f.lo_open, allow_nan=False, allow_infinity=False)
        options.append(below.map(_yaml_number))
    if f.hi is not None:
        above = st.floats(min_value=f.hi, exclude_min=not f.hi_open, allow_nan=False, allow_infinity=False)
        options.append(above.map(_yaml_number))
    if f.kind == "integer":
        options.append(st.floats(min_value=1.01, max_value=1e6).filter(lambda x: not x.is_integer()).map(repr))
    if f.key == "constellation.phasing":
        options.append(st.integers(min_value=4, max_value=10**6).map(str))  # 4 planes in SMALL
    return f"{f.key}={draw(st.one_of(options))}"


@st.composite
def _bad_other(draw):
    """A bad value for a choice, list, time or path key; or a bad key path."""
    kind = draw(st.sampled_from(["choice", "list", "item", "key", "path", "instant", "window", "horizon"]))
    text = st.text(min_size=1, max_size=30).filter(lambda s: "=" not in s and len(s.splitlines()) == 1)
    if kind == "choice":
        f = draw(st.sampled_from(_CHOICES))
        word = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)
                    .filter(lambda w: w not in f.choices))
        return f"{f.key}={word}"
    if kind == "list":
        f = draw(st.sampled_from(_LISTS))
        return f"{f.key}={draw(st.sampled_from(['[]', '{}', '7', 'city', 'null', '[[]]', '[null]']))}"
    if kind == "item":
        bad = draw(st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0, exclude_min=True),
                             st.just(math.nan)))
        return f"analysis.thresholds=[0.5, {_yaml_number(bad)}]"
    if kind == "key":
        sect = draw(st.sampled_from(sorted(schema.defaults()) + ["bogus", "Time", "link "]))
        name = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_.", min_size=1, max_size=40)
                    .filter(lambda n: n not in schema.defaults().get(sect, {}) and n != "cities_path"))
        return f"{sect}.{name}=1"
    if kind == "path":
        return f"traffic.cities={draw(text)}.csv_missing"
    if kind == "instant":
        bad = draw(st.sampled_from(['yesterday', '2026-13-01T00:00:00Z', '2026-01-01T00:00:00', '1e9', '[]']))
        return f"time.start_utc={bad}"
    if kind == "window":
        w = draw(st.one_of(st.floats(min_value=4.5, allow_nan=False),
                           st.floats(min_value=0.01, max_value=3.99).filter(lambda x: abs(x - round(x)) > 1e-6)))
        return f"analysis.windows_s=[1, {_yaml_number(w)}]"
    horizon = draw(st.floats(min_value=0.01, max_value=100).filter(lambda x: abs(x - round(x)) > 1e-6))
    return f"time.horizon_s={_yaml_number(horizon)}"


@settings(max_examples=350, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                    HealthCheck.too_slow])
@given(bad=st.one_of(_bad_number(), _bad_other()), good=st.lists(st.sampled_from(
    ["service.policy=bpc", "analysis.tau_method=geyer", "link.min_rate_hz=1e-3", "ground.alpha=0"]), max_size=2))
def test_generated_bad_set_vectors_exit_2_with_one_line(small_config, tmp_path, bad, good):
    argv = ["run", "--config", str(small_config), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]
    for s in good + [bad]:  # the bad one last: a later good one could repair it
        argv += ["--set", s]
    rc, err = _cli(argv)
    _one_line_error(rc, err)
    assert not (tmp_path / "out").exists()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                    HealthCheck.too_slow])
@given(kind=st.sampled_from(["bytes", "dup", "value"]), data=st.data())
def test_generated_bad_config_files_exit_2_with_one_line(small_config, tmp_path, kind, data):
    path = tmp_path / "gen.yaml"
    if kind == "bytes":  # arbitrary bytes holding at least one byte that is never UTF-8
        raw = data.draw(st.binary(max_size=200))
        cut = data.draw(st.integers(0, len(raw)))
        path.write_bytes(raw[:cut] + data.draw(st.sampled_from([b"\xff", b"\xc0", b"\xfe", b"\x80"])) + raw[cut:])
    elif kind == "dup":
        sect = data.draw(st.sampled_from(sorted(SMALL)))
        key = data.draw(st.sampled_from(sorted(SMALL[sect])))
        body = {s: dict(v) for s, v in SMALL.items()}
        text = yaml.safe_dump(body)
        path.write_text(text.replace(f"{sect}:\n", f"{sect}:\n  {key}: {json.dumps(SMALL[sect][key])}\n", 1))
    else:
        override = data.draw(st.one_of(_bad_number(), _bad_other()))
        key, value = override.split("=", 1)
        sect, name = key.split(".", 1)
        body = {s: dict(v) for s, v in SMALL.items()}
        body_text = yaml.safe_dump({s: v for s, v in body.items() if s != sect})
        sect_items = {k: v for k, v in body.get(sect, {}).items() if k != name}
        lines = [f"{json.dumps(sect)}:"] + [f"  {k}: {json.dumps(v)}" for k, v in sect_items.items()]
        lines.append(f"  {json.dumps(name)}: {value}")
        path.write_text(body_text + "\n".join(lines) + "\n")
    rc, err = _cli(["run", "--config", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"])
    _one_line_error(rc, err)
    assert not (tmp_path / "out").exists()
