"""Preflight budget (satqnet_core.budget): refusals before any allocation, caps, calibration.

The refusal cases are the issue's "nothing is refused for its size" list; they
run in one child process that records its own peak RSS, so "refused
instantly, under 0.5 GiB" is measured, not assumed.
"""

import io
import json
import os
import subprocess
import sys
import textwrap

import pytest

from satqnet_core import budget
from satqnet_core.budget import BudgetError, estimate, lattice_size, preflight
from satqnet_core.config import load_config
from satqnet_core.errors import ConfigError

GIB = 2**30
# A 16 GB machine's default (half its RAM): fixed so that the test means the same everywhere.
LIMIT_GIB = 8

# (verb, --set overrides, the key or word the one-line error must name)
REFUSED = [
    ("run", ["constellation.planes=1e9"], "estimated peak memory"),
    ("run", ["constellation.planes=100000", "constellation.sats_per_plane=10000"], "estimated peak memory"),
    ("run", ["ground.d_eq_km=0.01", "ground.min_spacing_km=0"], "ground (d_eq_km"),
    ("run", ["ground.d_eq_km=0.01", "ground.min_spacing_km=0", "ground.land=none"], "ground (d_eq_km"),
    ("run", ["ground.row_spacing_deg=1e-4"], "ground (d_eq_km"),
    ("run", ["ground.row_spacing_deg=1e-4", "ground.regions=[[0, 10, 0, 10]]"], "estimated peak memory"),
    ("run", ["analysis.phase_bins=1e9"], "analysis.phase_bins"),
    ("run", ["time.horizon_s=1e12"], "time.horizon_s"),
    ("run", ["time.horizon_s=1e9"], "estimated peak memory"),
    ("run", ["time.horizon_s=1e6", "time.step_s=0.001", "analysis.windows_s=[1]"], "estimated peak memory"),
    ("run", ["service.terminals=1e9"], "service.terminals"),
    ("run", ["link.max_zenith_deg=0.001"], "estimated peak memory"),
    ("grid", ["ground.row_spacing_deg=1e-4"], "ground (d_eq_km"),
    ("grid", ["ground.d_eq_km=0.01", "ground.min_spacing_km=0", "ground.regions=[[-60, 60, -180, 180]]"],
     "estimated peak memory"),
    ("bench", ["constellation.planes=1e9"], "estimated peak memory"),
]

# Peak RSS of this process image. VmHWM, not ru_maxrss: Linux carries ru_maxrss over
# execve, so a child of a large pytest process would report its parent's peak.
_PEAK = textwrap.dedent("""
    def peak_kib():
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
""")

_CHILD = _PEAK + textwrap.dedent("""
    import contextlib, io, json, os, resource, sys, time
    from satqnet_core import cli
    cases = json.loads(sys.argv[1])
    out = []
    for verb, sets, _ in cases:
        argv = [verb] + [a for s in sets for a in ("--set", s)]
        if verb == "run":
            argv += ["--out", os.path.join("runs", "x"), "--quiet"]
        if verb == "bench":
            argv += ["engine", "--out", "bench.json"]
        err = io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                rc = cli.main(argv)
            except SystemExit as exc:
                rc = exc.code
        out.append({"rc": rc, "stderr": err.getvalue(), "wall_s": time.perf_counter() - t0})
    print(json.dumps({"cases": out, "maxrss_kib": peak_kib()}))
""")


def test_issue_cases_are_refused_at_once_in_little_memory(tmp_path):
    env = dict(os.environ, SATQNET_MEMORY_LIMIT_GIB=str(LIMIT_GIB), SATQNET_CACHE_DIR="off")
    proc = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(REFUSED)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    for (verb, sets, word), r in zip(REFUSED, res["cases"]):
        lines = r["stderr"].strip().splitlines()
        assert r["rc"] == 2, (verb, sets, r)
        assert len(lines) == 1 and lines[0].startswith(f"satqnet {verb}: error: "), (sets, lines)
        assert word in lines[0], (sets, lines[0])
        assert "Traceback" not in r["stderr"]
    # nothing was built: the whole child (imports and all cases) stayed small
    assert res["maxrss_kib"] * 1024 < 0.5 * GIB, res["maxrss_kib"]
    assert not (tmp_path / "runs").exists()
    assert not (tmp_path / "stations.csv").exists()


def test_refusal_names_the_limit_and_the_way_out():
    cfg = load_config(overrides=["constellation.planes=1e9"])
    with pytest.raises(BudgetError) as exc:
        preflight(cfg, limit_b=LIMIT_GIB * GIB, stream=False)
    text = str(exc.value)
    assert "\n" not in text and "--yes" in text and "8 GiB" in text and "constellation" in text


def test_yes_overrides_the_memory_limit_but_not_the_caps():
    cfg = load_config(overrides=["link.max_zenith_deg=0.001"])
    with pytest.raises(BudgetError):
        preflight(cfg, limit_b=LIMIT_GIB * GIB, stream=False)
    est = preflight(cfg, yes=True, limit_b=LIMIT_GIB * GIB, stream=False)
    assert est.memory_b > LIMIT_GIB * GIB and est.largest_term() == "stations"
    with pytest.raises(ConfigError, match="service.terminals"):
        preflight(load_config(overrides=["service.terminals=5000"]), yes=True, stream=False)


def test_long_runs_announce_their_time():
    # 360 x 60 at 100 km for 1e7 s: the issue's silent 8 h 50 min start
    cfg = load_config(overrides=["constellation.planes=360", "constellation.sats_per_plane=60",
                                 "constellation.altitude_km=100", "time.horizon_s=1e7",
                                 "analysis.windows_s=[1, 60]"])
    err = io.StringIO()
    est = preflight(cfg, verb="run", limit_b=64 * GIB, stream=err)
    assert 3600 < est.time_s < 1e6
    line = err.getvalue().strip()
    assert line.startswith("satqnet run: estimated time ") and " h " in line and "\n" not in line
    quiet = io.StringIO()
    preflight(load_config(overrides=["time.horizon_s=600", "analysis.windows_s=[1, 60]"]), stream=quiet)
    assert quiet.getvalue() == ""  # under a minute: nothing printed


def test_memory_limit_default_and_env(monkeypatch):
    monkeypatch.delenv(budget.MEMORY_LIMIT_ENV, raising=False)
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert 0 < budget.memory_limit_bytes() <= total / 2
    monkeypatch.setenv(budget.MEMORY_LIMIT_ENV, "3")
    assert budget.memory_limit_bytes() == 3 * GIB
    monkeypatch.setenv(budget.MEMORY_LIMIT_ENV, "nan")
    with pytest.raises(ConfigError, match=budget.MEMORY_LIMIT_ENV):
        budget.memory_limit_bytes()


def test_lattice_size_without_building_it():
    from satqnet_core.ground import lattice_points

    for over in ([], ["ground.alpha=-1", "ground.d_eq_km=300"], ["ground.alpha=2", "ground.row_spacing_deg=1.7"],
                 ["ground.min_spacing_km=0", "ground.d_eq_km=250", "ground.row_spacing_deg=90"]):
        g = load_config(overrides=over)["ground"]
        lat, _, _ = lattice_points(g["alpha"], g["d_eq_km"], g["row_spacing_deg"], g["min_spacing_km"])
        points, in_regions, density = lattice_size(g)
        assert points == lat.size == in_regions, over
        assert density > 0
    # a sampled lattice (1.8 million rows) is estimated, not built
    g = load_config(overrides=["ground.row_spacing_deg=1e-4", "ground.d_eq_km=1000",
                               "ground.min_spacing_km=1000"])["ground"]
    points, _, _ = lattice_size(g)
    ref = load_config(overrides=["ground.row_spacing_deg=0.01", "ground.d_eq_km=1000", "ground.min_spacing_km=1000"])
    ref_points, _, _ = lattice_size(ref["ground"])
    assert points == pytest.approx(100 * ref_points, rel=0.01)


def test_regions_bound_the_station_estimate():
    g = load_config(overrides=["ground.land=none", "ground.regions=[[30, 60, -10, 40]]"])["ground"]
    from satqnet_core.scenario import build_ground

    n = build_ground({"ground": g}).n
    _, in_regions, _ = lattice_size(g)
    assert n <= in_regions <= 1.5 * n + 10


def test_caps_keep_small_valid_configs():
    # a region of a handful of stations keeps the default T = 7 and 12 phase bins on 10 epochs
    cfg = load_config(overrides=["ground.land=none", "ground.regions=[[0, 5, 0, 5]]", "time.horizon_s=10",
                                 "analysis.windows_s=[1]"])
    preflight(cfg, stream=False)
    with pytest.raises(ConfigError, match=r"analysis.phase_bins = 13 .*\[1, 12\]"):
        preflight(load_config(overrides=["time.horizon_s=10", "analysis.windows_s=[1]",
                                         "analysis.phase_bins=13"]), stream=False)
    with pytest.raises(ConfigError, match=r"service.terminals = 2581 .*\[2, 2580\]"):
        preflight(load_config(overrides=["service.terminals=2581"]), stream=False)
    preflight(load_config(overrides=["service.terminals=2580"]), stream=False, limit_b=64 * GIB)


def test_grid_budget_is_the_ground_only():
    cfg = load_config(overrides=["constellation.planes=1e9", "service.terminals=1e9"])
    est = preflight(cfg, verb="grid", scope="ground", limit_b=LIMIT_GIB * GIB, stream=False)
    assert set(est.terms) == {"base", "ground"}


@pytest.mark.parametrize("source", ["baseline", "twin.yaml", "paper-lite"])
def test_valid_runs_pass_preflight(source):
    """The baseline, the twin's config and every point of the shipped lite sweep fit a 4 GiB limit."""
    from satqnet_core.config import config_dir
    from satqnet_core.sweep import expand_sweep, load_sweep

    if source == "baseline":
        cfgs = [load_config()]
    elif source == "twin.yaml":
        cfgs = [load_config(overrides=["time.horizon_s=3600", "analysis.windows_s=[1, 10, 60, 3600]"])]
    else:
        cfgs = [p.cfg for p in expand_sweep(load_sweep(config_dir() / "sweeps" / "paper-lite.yaml"))]
    for cfg in cfgs:
        preflight(cfg, limit_b=4 * GIB, stream=False)
        assert "plots" in preflight(cfg, limit_b=4 * GIB, stream=False, plots=True).terms
        # even without the snapped-station cache (the 1.4 GB land mask counted)
        est = estimate(cfg)
        assert est.memory_b < 4 * GIB


def test_paper_sweep_extremes_pass_preflight():
    """The paper sweep's largest corners (21600 satellites, T = 15, 1400 km, alpha -1) fit 4 GiB."""
    for over in (["constellation.planes=360", "constellation.sats_per_plane=60", "service.terminals=15"],
                 ["constellation.altitude_km=1400", "constellation.planes=360", "constellation.sats_per_plane=60",
                  "service.policy=bpc", "service.terminals=15"],
                 ["ground.alpha=-1", "ground.d_eq_km=200"]):
        preflight(load_config(overrides=over), limit_b=4 * GIB, stream=False)


_MEASURE = _PEAK + textwrap.dedent("""
    import json, resource, sys
    from satqnet_core.config import load_config
    from satqnet_core.budget import estimate
    from satqnet_core.run import run_config
    cfg = load_config(overrides=json.loads(sys.argv[1]))
    est = estimate(cfg)
    run_config(cfg)
    print(json.dumps({"estimate_b": est.memory_b, "maxrss_b": peak_kib() * 1024}))
""")


def test_memory_estimate_bounds_a_measured_run():
    """Calibration: a small run's peak RSS is below its estimate and within a factor 3 of it."""
    over = ["time.horizon_s=300", "analysis.windows_s=[1, 60]", "ground.land=none", "constellation.planes=60",
            "constellation.sats_per_plane=20"]
    proc = subprocess.run([sys.executable, "-c", _MEASURE, json.dumps(over)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["maxrss_b"] <= r["estimate_b"] <= 3 * r["maxrss_b"], r


def test_a_satellite_count_beyond_any_machine_is_one_line(capsys):
    """Found by the CLI fuzz: planes=1e308 became an int too large for a float inside the estimate."""
    from satqnet_core.cli import main

    for argv in (["bench", "--set", "constellation.planes=1e308"],
                 ["run", "--quiet", "--set", "constellation.planes=1e9", "--set", "constellation.sats_per_plane=1e7"]):
        assert main(argv) == 2
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert len(err) == 1 and "at most 1000000000000000 satellites" in err[0], err
