"""Tests of satqnet_core.sweep and ``satqnet sweep``: expansion, validation, execution, resume.

Configurations are small: a European region of the lattice without land
handling (58 stations), 200-600 satellites, 120 s at 1 s, so each runs in
tens of milliseconds and the files' time goes to starting worker pools.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from satqnet_core import cli
from satqnet_core.config import config_hash, load_config
from satqnet_core.errors import ConfigError
from satqnet_core.sweep import (
    ResultStore,
    expand_sweep,
    filter_names,
    load_sweep,
    parse_filter,
    read_results,
    run_config,
    run_sweep,
)

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "satqnet_core"

BASE = {
    "time": {"horizon_s": 120},
    "constellation": {"planes": 20, "sats_per_plane": 20},
    "ground": {"land": "none", "regions": [[30, 60, -10, 40]]},
    "analysis": {"thresholds": [0.3, 0.6, 0.9], "windows_s": [1, 10]},
}
# Rows per configuration in the waits table: criteria x thresholds x windows.
ROWS_PER_CONFIG = 2 * 3 * 2
# Columns that depend on the machine or the clock, not on the model.
VOLATILE = ("timing.", "traffic.cities_path")


@pytest.fixture
def base_path(tmp_path):
    p = tmp_path / "base.yaml"
    p.write_text(yaml.safe_dump(BASE))
    return p


def write_sweep(tmp_path, doc, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def stable(df):
    """Model columns only, sorted, for comparing two runs of the same configurations."""
    cols = [c for c in df.columns if not c.startswith(VOLATILE)]
    keys = [c for c in ("config_hash", "criterion", "threshold", "window_s") if c in cols]
    return df[cols].sort_values(keys).reset_index(drop=True)


# --------------------------------------------------------------------------
# Expansion


def test_product_with_ranges_counts_and_types(tmp_path, base_path):
    spec = load_sweep(write_sweep(tmp_path, {
        "base": str(base_path),
        "axes": {"constellation.planes": {"start": 10, "stop": 30, "step": 10},
                 "constellation.polar_fraction": {"start": 0.0, "stop": 0.3, "step": 0.1}},
    }))
    points = expand_sweep(spec)
    assert len(points) == 3 * 4
    planes = [p.values["constellation.planes"] for p in points]
    fpol = [p.values["constellation.polar_fraction"] for p in points]
    assert planes[:4] == [10] * 4 and all(isinstance(v, int) for v in planes)
    # Float ranges are rounded, so 0.1-steps are exactly 0.1, 0.2, 0.3 (stable config hashes).
    assert fpol[:4] == [0.0, 0.1, 0.2, 0.3]
    assert {p.cfg["constellation"]["planes"] for p in points} == {10, 20, 30}
    assert len({p.config_hash for p in points}) == 12


def test_zip_linked_axes_blocks_and_dedup(tmp_path, base_path):
    spec = load_sweep(write_sweep(tmp_path, {
        "base": str(base_path),
        "set": {"service.policy": "mpc"},
        "blocks": [
            {"name": "z", "mode": "zip",
             "axes": {"service.policy": ["bpc", "mpc"], "service.terminals": [2, 5]}},
            {"name": "ladder",
             "axes": {"constellation.planes, constellation.sats_per_plane": [[10, 20], [20, 10]],
                      "service.terminals": [5, 7]}},
            # Same configuration as ladder's (10, 20, T = 7): listed once, in both blocks.
            {"name": "dup", "set": {"constellation.planes": 10, "service.terminals": 7}},
        ],
    }))
    points = expand_sweep(spec)
    z = [p for p in points if p.blocks[0] == "z"]
    assert [(p.cfg["service"]["policy"], p.cfg["service"]["terminals"]) for p in z] == [("bpc", 2), ("mpc", 5)]
    ladder = [p for p in points if "ladder" in p.blocks]
    assert [(p.cfg["constellation"]["planes"], p.cfg["constellation"]["sats_per_plane"],
             p.cfg["service"]["terminals"]) for p in ladder] == [(10, 20, 5), (10, 20, 7), (20, 10, 5), (20, 10, 7)]
    assert len(points) == 2 + 4
    shared = [p for p in points if p.blocks == ["ladder", "dup"]]
    assert len(shared) == 1 and shared[0].cfg["service"]["terminals"] == 7


def test_filters_use_config_keys_and_derived_names(tmp_path, base_path):
    spec = load_sweep(write_sweep(tmp_path, {
        "base": str(base_path),
        "axes": {"constellation.planes": [10, 20, 30], "service.terminals": [2, 7],
                 "service.policy": ["bpc", "mpc"]},
        "filters": ["n_satellites * service.terminals <= 2800",
                    "(service.policy == 'bpc') == (service.terminals == 2)"],
    }))
    got = sorted((p.cfg["constellation"]["planes"], p.cfg["service"]["terminals"]) for p in expand_sweep(spec))
    # N_sat = 20 * planes; N_sat * T <= 2800 keeps T = 7 only up to 20 planes; bpc goes with T = 2.
    assert got == [(10, 2), (10, 7), (20, 2), (20, 7), (30, 2)]


def test_filter_excludes_point_before_it_is_validated(tmp_path, base_path):
    # phasing 15 is invalid with 10 planes (allowed 0..9); the filter removes that point first.
    spec = load_sweep(write_sweep(tmp_path, {
        "base": str(base_path),
        "axes": {"constellation.planes": [10, 20], "constellation.phasing": [15]},
        "filters": ["constellation.planes > 10"],
    }))
    assert [p.cfg["constellation"]["planes"] for p in expand_sweep(spec)] == [20]


def test_filter_evaluator_is_safe():
    names = {"n_satellites": 400, "service.terminals": 7, "service.policy": "mpc"}
    assert parse_filter("n_satellites * service.terminals <= 2800").evaluate(names)
    assert parse_filter("service.policy in ('mpc', 'bpc') and not n_satellites > 400").evaluate(names)
    assert parse_filter("-n_satellites // 3 % 7 == 2").evaluate(names) == ((-400 // 3) % 7 == 2)
    for bad in ("__import__('os').system('true')", "(1).real", "lambda: 1", "n_satellites[0]",
                "[x for x in (1, 2)]", "n_satelites > 3", "service.terminal > 2", "1 +", ""):
        with pytest.raises(ConfigError) as info:
            parse_filter(bad)
        assert info.value.key == "sweep filter"
    with pytest.raises(ConfigError, match="exponents"):
        parse_filter("2 ** 10 ** 10 > n_satellites").evaluate(names)
    with pytest.raises(ConfigError, match="true or false"):
        parse_filter("n_satellites + 1").evaluate(names)


def test_filter_names_of_a_config(base_path):
    cfg = load_config(base_path, ["service.terminals=5"])
    names = filter_names(cfg)
    assert names["n_satellites"] == 400 and names["n_terminals"] == 2000
    assert names["n_epochs"] == 120 and names["n_planes"] == 20
    assert names["ground.land"] == "none"


@pytest.mark.parametrize("axes, key, value, allowed", [
    ({"constellation.plane": [1]}, "sweep axis (sweep)", "constellation.plane", "constellation.planes"),
    ({"constellation.planes": []}, "sweep axis constellation.planes", [], "non-empty"),
    ({"constellation.planes": {"start": 10, "stop": 5, "step": 1}}, "sweep axis constellation.planes",
     {"start": 10, "stop": 5, "step": 1}, "stop >= start"),
    ({"constellation.planes": [10, 0]}, "sweep axis constellation.planes (block main)", 0, ">= 1"),
    ({"service.policy": ["mpc", "pmc"]}, "sweep axis service.policy (block main)", "pmc", "bpc | mpc"),
    ({"ground.regions": [None, [[1, 2, 3]]]}, "sweep axis ground.regions (block main)", [[1, 2, 3]], "lat_min"),
])
def test_bad_axes_fail_before_any_work(tmp_path, base_path, capsys, axes, key, value, allowed):
    path = write_sweep(tmp_path, {"base": str(base_path), "axes": axes})
    with pytest.raises(ConfigError) as info:
        expand_sweep(load_sweep(path))
    assert info.value.key == key and info.value.value == value and allowed in info.value.allowed
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert key in err and repr(value) in err
    assert not out.exists()


def test_unequal_zip_axes_and_unknown_keys_are_errors(tmp_path, base_path):
    with pytest.raises(ConfigError, match="equal length"):
        load_sweep(write_sweep(tmp_path, {"base": str(base_path), "mode": "zip",
                                          "axes": {"service.terminals": [2, 3], "service.policy": ["mpc"]}}))
    with pytest.raises(ConfigError, match="sweep key"):
        load_sweep(write_sweep(tmp_path, {"base": str(base_path), "axis": {}}))
    with pytest.raises(ConfigError, match="config key"):
        load_sweep(write_sweep(tmp_path, {"base": str(base_path), "set": {"time.horizon": 60}}))


def test_combination_error_names_the_point(tmp_path, base_path):
    # A 60 s horizon is valid, but the window list then holds a window longer than the trace.
    path = write_sweep(tmp_path, {"base": str(base_path), "set": {"analysis.windows_s": [1, 100]},
                                  "axes": {"time.horizon_s": [120, 60]}})
    with pytest.raises(ConfigError) as info:
        expand_sweep(load_sweep(path))
    assert info.value.key.startswith("analysis.windows_s[1] (block main: time.horizon_s=60")


def test_override_order_command_line_last(tmp_path, base_path):
    spec = load_sweep(write_sweep(tmp_path, {"base": str(base_path), "set": {"constellation.planes": 10},
                                             "axes": {"service.terminals": [3, 4]}}))
    pts = expand_sweep(spec)
    assert {p.cfg["constellation"]["planes"] for p in pts} == {10}
    pts = expand_sweep(spec, ["service.terminals=6"])
    assert [p.cfg["service"]["terminals"] for p in pts] == [6]  # both axis points collapse to one


# --------------------------------------------------------------------------
# Execution


def planes_sweep(tmp_path, base_path, planes, extra_blocks=()):
    return write_sweep(tmp_path, {
        "name": "planes",
        "base": str(base_path),
        "blocks": [{"name": "planes", "axes": {"constellation.planes": list(planes)}}, *extra_blocks],
    })


def test_local_pool_writes_one_part_per_configuration(tmp_path, base_path):
    spec = load_sweep(planes_sweep(tmp_path, base_path, [10, 20, 30]))
    points = expand_sweep(spec)
    out = tmp_path / "out"
    outcome = run_sweep(points, out, spec=spec, workers=2, progress=False)
    assert (outcome.done, outcome.skipped, outcome.failed, outcome.total) == (3, 0, 0, 3)
    res = read_results(out)
    waits, series = res["waits"], res["series"]
    assert len(series) == 3 and len(waits) == 3 * ROWS_PER_CONFIG
    assert sorted(series["n_satellites"]) == [200, 400, 600]
    assert set(series["n_terminals"]) == {7 * n for n in (200, 400, 600)}
    assert set(series["n_stations"]) == {58}
    for col in ("constellation.planes", "ground.regions", "forward_wait.mean_s", "down_runs.p90_s",
                "accumulation.mean_s", "phase.count", "series.S.mean", "up_fraction"):
        assert col in waits
    assert json.loads(waits["ground.regions"].iloc[0]) == [[30.0, 60.0, -10.0, 40.0]]
    assert res["manifest"]["n_points"] == 3 and res["manifest"]["name"] == "planes"

    # The sweep ran the same engine as `satqnet run`: compare one configuration end to end.
    p = next(p for p in points if p.cfg["constellation"]["planes"] == 30)
    direct = run_config(p.cfg)["summary"]
    rows = waits[waits["config_hash"] == p.config_hash]
    for w in direct["waits"]:
        row = rows[(rows["criterion"] == w["criterion"]) & np.isclose(rows["threshold"], w["threshold"])
                   & np.isclose(rows["window_s"], w["window_s"])]
        assert len(row) == 1
        got = row["forward_wait.mean_s"].iloc[0]
        want = w["forward_wait"]["mean_s"]
        assert (np.isnan(got) and want is None) or got == pytest.approx(want, abs=1e-12)
        assert row["up_fraction"].iloc[0] == pytest.approx(w["up_fraction"], abs=1e-15)
    s_row = series[series["config_hash"] == p.config_hash]
    assert s_row["series.S.mean"].iloc[0] == pytest.approx(direct["series"]["S"]["mean"], rel=1e-12)
    assert p.config_hash == config_hash(p.cfg)

    again = run_sweep(points, out, spec=spec, workers=2, progress=False)
    assert (again.done, again.skipped, again.failed) == (0, 3, 0)


def test_failed_configuration_is_recorded_and_others_complete(tmp_path, base_path, capsys):
    # A box between lattice rows (rows every 3.6 deg): valid config, no station at run time.
    empty = {"name": "empty", "set": {"ground.regions": [[31.0, 32.0, 0.0, 10.0]]}}
    path = planes_sweep(tmp_path, base_path, [10, 20], extra_blocks=[empty])
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 1
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "3 configurations: 2 done, 0 skipped" in line and "1 failed" in line
    res = read_results(out)
    assert len(res["series"]) == 2
    err = res["errors"]
    assert len(err) == 1 and err["error_type"].iloc[0] == "ConfigError"
    assert "ground.regions" in err["error"].iloc[0] and "at least one ground station" in err["error"].iloc[0]
    cfg = json.loads(err["config_json"].iloc[0])
    assert cfg["ground"]["regions"] == [[31.0, 32.0, 0.0, 10.0]]
    assert err["config_hash"].iloc[0] == config_hash(cfg)

    # A rerun retries the failed configuration (and only it); --no-retry-failed skips it.
    spec = load_sweep(path)
    again = run_sweep(expand_sweep(spec), out, spec=spec, workers=1, progress=False)
    assert (again.done, again.skipped, again.failed) == (0, 2, 1)
    skip = run_sweep(expand_sweep(spec), out, spec=spec, workers=1, progress=False, retry_failed=False)
    assert (skip.done, skip.skipped, skip.failed) == (0, 3, 0)


def test_kill_minus_9_loses_only_configurations_in_flight(tmp_path, base_path):
    planes = list(range(10, 42, 2))  # 16 configurations
    path = planes_sweep(tmp_path, base_path, planes)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # One worker and a 1200 s horizon: with 15 configurations of ~0.1-0.2 s each left when the
    # first part lands, the kill (polled every 20 ms) arrives long before the last one.
    cmd = [sys.executable, "-m", "satqnet_core.cli", "sweep", str(path), "--out", str(out), "--workers", "1",
           "--quiet", "--set", "time.horizon_s=1200"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    series_dir = out / "results" / "series"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if series_dir.is_dir() and any(series_dir.glob("part-*.parquet")):
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        # The pool's orphaned worker and forkserver are ours too: end the session we started.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in series_dir.glob("part-*.parquet")}
    assert 1 <= len(before) < len(planes)

    spec = load_sweep(path)
    points = expand_sweep(spec, ["time.horizon_s=1200"])
    again = run_sweep(points, out, spec=spec, workers=2, progress=False)
    assert again.skipped == len(before) and again.done == len(planes) - len(before) and again.failed == 0
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in series_dir.glob("part-*.parquet")}
    assert len(after) == len(planes)
    assert all(after[name] == stamp for name, stamp in before.items())  # nothing ran twice
    assert not list((out / "results").rglob("*.tmp-*"))

    clean = tmp_path / "clean"
    run_sweep(points, clean, spec=spec, workers=2, progress=False)
    a, b = read_results(out), read_results(clean)
    pd.testing.assert_frame_equal(stable(a["waits"]), stable(b["waits"]))
    pd.testing.assert_frame_equal(stable(a["series"]), stable(b["series"]))


def test_dask_local_cluster_matches_process_pool(tmp_path, base_path):
    distributed = pytest.importorskip("distributed")
    spec = load_sweep(planes_sweep(tmp_path, base_path, [10, 30]))
    points = expand_sweep(spec)
    local = run_sweep(points, tmp_path / "local", spec=spec, workers=2, progress=False)
    assert local.done == 2
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        outcome = run_sweep(points, tmp_path / "dask", spec=spec, dask=cluster.scheduler_address,
                            progress=False)
        assert (outcome.done, outcome.failed) == (2, 0)
        with distributed.Client(cluster) as client:
            assert len(client.nthreads()) == 2
    a, b = read_results(tmp_path / "local"), read_results(tmp_path / "dask")
    pd.testing.assert_frame_equal(stable(a["waits"]), stable(b["waits"]))


def test_result_store_ignores_stale_temporaries(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    dead = tmp_path / "results" / "series" / "part-abc.parquet.tmp-999999999"
    dead.write_bytes(b"partial")
    store.prepare()
    assert not dead.exists()
    assert read_results(tmp_path)["series"].empty


def test_presets_load_and_paper_lite_covers_every_report_family():
    paper = load_sweep("paper")
    assert [b.name for b in paper.blocks] == ["ground", "constellation", "service"]
    assert paper.base_path.name == "baseline.yaml"
    lite = load_sweep("paper-lite")
    points = expand_sweep(lite)
    assert len(points) == 654
    cfgs = [p.cfg for p in points]
    assert {c["time"]["horizon_s"] for c in cfgs} == {3600.0}
    assert {c["ground"]["alpha"] for c in cfgs} >= {-1.0, 0.0, 0.8}
    assert {(c["service"]["policy"], c["service"]["terminals"]) for c in cfgs} == {
        ("bpc", 2), ("mpc", 3), ("mpc", 4), ("mpc", 5), ("mpc", 6), ("mpc", 7)}
    assert {c["constellation"]["polar_fraction"] for c in cfgs} == {0.0, 0.05, 0.1, 0.15}
    assert {c["constellation"]["altitude_km"] for c in cfgs} == {500.0, 550.0, 700.0, 900.0, 1200.0, 1400.0}
    assert max(p.n_satellites for p in points) == 4800
    # S = 40 and 60 at low altitude within 5000 satellites (e.g. 120 x 40 at 550 km)
    assert {(c["constellation"]["planes"], c["constellation"]["sats_per_plane"]) for c in cfgs
            if c["constellation"]["altitude_km"] <= 700} >= {(120, 40), (60, 60)}
    assert all(p.n_satellites * p.cfg["service"]["terminals"] <= 15000 for p in points
               if "service" in p.blocks)
    # one constellation grid for every block: each family runs the same (altitude, planes, S) points
    def grid(block):
        return {(p.cfg["constellation"]["altitude_km"], p.cfg["constellation"]["planes"],
                 p.cfg["constellation"]["sats_per_plane"]) for p in points if block in p.blocks}
    assert grid("ground") == grid("constellation") == grid("constellation-no-876")
    assert len(grid("ground")) == 26
