"""End to end: `satqnet run` on a small config, summary contract, reproducibility."""

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from satqnet_core import cli
from satqnet_core.config import load_config
from satqnet_core.engine import run_trace
from satqnet_core.run import run_config
from satqnet_core.scenario import Scenario
from satqnet_core.waits import forward_waits

SMALL = [
    "time.horizon_s=240",
    "analysis.windows_s=[1, 10, 60, 240]",
    "constellation.planes=30",
    "constellation.sats_per_plane=12",
    "ground.land=none",
    "ground.d_eq_km=900",
]


def run_cli(tmp_path, name, extra=()):
    out = tmp_path / name
    args = ["run", "--out", str(out), "--quiet"]
    for s in SMALL + list(extra):
        args += ["--set", s]
    assert cli.main(args) == 0
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return run_cli(tmp_path_factory.mktemp("run"), "a")


def test_run_directory_layout(run_dir):
    for name in ("config.resolved.yaml", "summary.json", "epochs.parquet",
                 "plots/connectivity_timeseries.png", "plots/down_runs.png", "plots/stations_map.png"):
        assert (run_dir / name).is_file(), name
    assert not (run_dir / "INCOMPLETE").exists()
    # the resolved config is itself a valid config that reproduces the run
    cfg = load_config(run_dir / "config.resolved.yaml")
    assert cfg["constellation"]["planes"] == 30


def test_summary_keys_and_ranges(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    for key in ("version", "config_hash", "n_satellites", "n_stations", "n_cities", "n_epochs", "series", "waits"):
        assert key in s
    assert s["n_satellites"] == 360 and s["n_cities"] == 120 and s["n_epochs"] == 240
    for name in ("S", "E", "lcc_frac", "city_frac"):
        block = s["series"][name]
        assert set(block) == {"mean", "se", "tau_int", "n_eff"}
    assert 0 <= s["series"]["city_frac"]["mean"] <= 1 and 0 <= s["series"]["lcc_frac"]["mean"] <= 1
    assert s["series"]["S"]["mean"] > 0
    assert len(s["waits"]) == 2 * 6 * 4
    for w in s["waits"]:
        assert w["criterion"] in ("city", "lcc") and 0 < w["threshold"] <= 1
        assert 0 <= w["up_fraction"] <= 1
        d, f = w["down_runs"], w["forward_wait"]
        assert set(d) >= {"count", "mean_s", "std_s", "p10_s", "p50_s", "p90_s", "tau_int", "n_eff", "se_s"}
        assert set(f) >= {"mean_s", "censored_fraction", "mean_down_s", "renewal_estimate_s"}
        assert "mean_s" in w["accumulation"]
        if d["count"]:
            assert d["p10_s"] <= d["p50_s"] <= d["p90_s"]
        if f["mean_s"] is not None:
            assert f["mean_s"] >= 0
    # longer memory windows never lower the up fraction (unions are monotone in W)
    for crit in ("city", "lcc"):
        for th in {w["threshold"] for w in s["waits"]}:
            ups = [w["up_fraction"] for w in sorted(s["waits"], key=lambda w: w["window_s"])
                   if w["criterion"] == crit and w["threshold"] == th]
            assert all(a <= b + 1e-12 for a, b in zip(ups, ups[1:]))


def test_epochs_table_matches_summary(run_dir):
    t = pq.read_table(run_dir / "epochs.parquet").to_pydict()
    assert list(t) == ["t_s", "lcc_frac", "city_frac", "S", "E", "n_edges"]
    assert len(t["t_s"]) == 240 and t["t_s"][:3] == [0.0, 1.0, 2.0]
    s = json.loads((run_dir / "summary.json").read_text())
    assert np.mean(t["city_frac"]) == pytest.approx(s["series"]["city_frac"]["mean"], rel=1e-12)


def test_forward_wait_of_summary_equals_waits_of_trace(run_dir):
    cfg = load_config(run_dir / "config.resolved.yaml")
    scn = Scenario.from_config(cfg)
    trace = run_trace(scn)
    s = json.loads((run_dir / "summary.json").read_text())
    ti = 0
    w = next(x for x in s["waits"] if x["criterion"] == "city" and x["threshold"] == trace.thresholds[ti]
             and x["window_s"] == 1.0)
    wk = forward_waits(trace.city_frac * trace.total_pairs >= trace.need_pairs[ti], 1.0)
    finite = wk[np.isfinite(wk)]
    expect = float(finite.mean()) if finite.size else None
    if expect is None:
        assert w["forward_wait"]["mean_s"] is None
    else:
        assert w["forward_wait"]["mean_s"] == pytest.approx(expect, rel=1e-12)


def test_same_config_gives_byte_identical_outputs(run_dir, tmp_path):
    b = run_cli(tmp_path, "b")
    sa = json.loads((run_dir / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    sa.pop("timing"), sb.pop("timing")
    assert json.dumps(sa) == json.dumps(sb)
    assert pq.read_table(run_dir / "epochs.parquet").equals(pq.read_table(b / "epochs.parquet"))


def test_run_config_is_the_run_directory_content(run_dir):
    cfg = load_config(run_dir / "config.resolved.yaml")
    result = run_config(cfg)
    s = json.loads((run_dir / "summary.json").read_text())
    timing = s.pop("timing")
    assert result.summary == s
    assert set(result.timing) | {"epochs_per_s"} == set(timing)  # the CLI adds the engine's rate
    assert result.scenario.counts() == {"n_satellites": 360, "n_stations": result.scenario.n_stations,
                                        "n_cities": 120,
                                        "period_s": result.scenario.constellation.primary_period_s}
    t = pq.read_table(run_dir / "epochs.parquet").to_pydict()
    np.testing.assert_array_equal(t["S"], result.trace.S)
    # a prebuilt scenario (as the CLI and bench pass it): same content, its build not timed here
    again = run_config(cfg, scenario=result.scenario)
    assert again.summary == s and "scenario_s" not in again.timing


def test_interrupted_run_is_marked_incomplete(tmp_path, monkeypatch):
    import satqnet_core.run as run

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run, "run_trace", boom)
    out = tmp_path / "cut"
    args = ["run", "--out", str(out), "--quiet"] + sum((["--set", s] for s in SMALL), [])
    assert cli.main(args) == 130
    assert (out / "INCOMPLETE").is_file()
    assert "interrupted" in (out / "INCOMPLETE").read_text()
    assert not (out / "summary.json").exists()
    assert (out / "config.resolved.yaml").is_file()


@pytest.mark.parametrize("override,key", [
    ("analysis.thresholds=[1.5]", "analysis.thresholds[0]"),
    ("analysis.windows_s=[2.5]", "analysis.windows_s[0]"),
    ("service.terminals=1", "service.terminals"),
    ("service.policy=ring", "service.policy"),
])
def test_bad_input_fails_before_any_work(tmp_path, capsys, override, key):
    out = tmp_path / "never"
    assert cli.main(["run", "--out", str(out), "--set", override]) == 2
    err = capsys.readouterr().err
    assert key in err and "allowed" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_grid_command_writes_stations(tmp_path, capsys):
    out = tmp_path / "stations.csv"
    assert cli.main(["grid", "--set", "ground.land=none", "--set", "ground.alpha=-1", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "id,lat_deg,lon_deg,row,snapped,x_m,y_m,z_m"
    n = len(lines) - 1
    assert f"{n} stations" in capsys.readouterr().out
    row = lines[1].split(",")
    x, y, z = (float(v) for v in row[5:8])
    assert math.sqrt(x * x + y * y + z * z) == pytest.approx(6371e3, abs=1.0)


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert "satqnet" in capsys.readouterr().out
    assert cli.main([]) == 0
