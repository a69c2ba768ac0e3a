"""Core-hours of a sweep from a measured sample (satqnet_core.sweep.cost, ``satqnet sweep --cost-from DIR``).

The hand-made sweep has 8 configurations (60 epochs each) in 2 strata:
alpha -1 and alpha 0.8 (ground block, ADS, MPC), each with planes 20 / 40
(10 satellites per plane: 200 / 400 satellites, 12000 / 24000
satellite-epochs) and T = 5 / 7. Configurations differing only in T fuse:
the sweep has 4 passes of 2. The stores are written with ResultStore's own
write_success, with wall times chosen so the estimate is arithmetic.
"""

import math

import pytest
import yaml

from satqnet_core import cli
from satqnet_core.errors import ConfigError
from satqnet_core.sweep import ResultStore, expand_sweep, load_sweep
from satqnet_core.sweep.cost import estimate_from_sample, format_estimate, read_sample_timings
from satqnet_core.sweep.sample import strata

BASE = {"time": {"horizon_s": 60}, "ground": {"land": "none"}, "analysis": {"windows_s": [1, 10]}}
SWEEP = {
    "name": "cost",
    "base": "base.yaml",
    "blocks": [{"name": "ground", "axes": {"ground.alpha": [-1, 0.8], "constellation.planes": [20, 40],
                                           "constellation.sats_per_plane": [10], "service.terminals": [5, 7]}}],
}
A, B = ("ground", "alpha -1", "ADS", "MPC"), ("ground", "alpha > 0", "ADS", "MPC")
K = 60  # epochs


@pytest.fixture()
def sweep_file(tmp_path):
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(BASE))
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return tmp_path / "s.yaml"


@pytest.fixture()
def points(sweep_file):
    return expand_sweep(load_sweep(sweep_file))


def _point(points, alpha, planes, terminals):
    (p,) = [p for p in points if p.cfg["ground"]["alpha"] == alpha and p.cfg["constellation"]["planes"] == planes
            and p.cfg["service"]["terminals"] == terminals]
    return p


def _write(root, point, wall_s, shared=None, timing=True):
    """One finished configuration as the sweep driver writes it; ``shared``: a fused pass's split timings."""
    summary = {"version": "test", "n_satellites": point.n_satellites, "n_stations": 3, "n_cities": 2,
               "n_epochs": K, "step_s": 1.0, "series": {"S": {"mean": 0.5}},
               "waits": [{"criterion": "S", "threshold": 0.5, "window_s": 1.0, "up_fraction": 0.9}]}
    setup, engine, scenario = shared or (0.001 * wall_s, 0.9 * wall_s, 0.002 * wall_s)
    times = {"setup_s": setup, "engine_s": engine, "total_s": setup + engine, "threads": 1.0,
             "scenario_s": scenario, "statistics_s": 0.01, "wall_s": wall_s}
    store = ResultStore(root)
    store.prepare()
    store.write_success(point, {"summary": summary, "timing": times if timing else None})


def _hand_store(root, points, with_b=True):
    # stratum A, both alone: 1 s on 12000 satellite-epochs, 3 s on 24000
    _write(root, _point(points, -1, 20, 5), 1.0)
    _write(root, _point(points, -1, 40, 7), 3.0)
    if with_b:
        # stratum B: 2 s alone on 24000; a fused pass of T = 5 and T = 7 at planes 20, 0.8 s each
        _write(root, _point(points, 0.8, 40, 5), 2.0)
        for t in (5, 7):
            _write(root, _point(points, 0.8, 20, t), 0.8, shared=(0.01, 0.7, 0.02))


def test_the_hand_sweep_has_two_strata_of_four(points):
    assert {k: len(v) for k, v in strata(points).items()} == {A: 4, B: 4}
    assert sorted(p.cost for p in points) == [12000] * 4 + [24000] * 4


def test_ratio_estimator_per_stratum_by_hand(tmp_path, points):
    _hand_store(tmp_path / "s", points)
    est = estimate_from_sample(points, tmp_path / "s")
    assert (est.n_configs, est.n_measured, est.n_alone, est.n_fused, est.n_sample_passes) == (8, 5, 3, 2, 1)
    a, b = est.strata
    assert (a.stratum, a.n_measured, a.n_configs, a.satellite_epochs) == (A, 2, 4, 72000)
    # A: R = 4 s / 36000; X = 72000 -> 8 s. Residuals -1/3, +1/3: s^2 = 2/9; se^2 = 4^2 (1 - 2/4) (2/9) / 2 = 8/9
    assert a.rate_s == pytest.approx(4 / 36000) and a.core_s == pytest.approx(8.0)
    assert a.se_s == pytest.approx(math.sqrt(8 / 9))
    # B as measured (fused members at their shares): R = 3.6 / 48000; X = 72000 -> 5.4 s.
    # Residuals 0.2, -0.1, -0.1: s^2 = 0.03; se^2 = 16 (1 - 3/4) 0.03 / 3 = 0.04
    assert b.n_measured == 3 and b.core_s == pytest.approx(5.4) and b.se_s == pytest.approx(0.2)
    assert est.core_s == pytest.approx(13.4) and est.se_s == pytest.approx(math.sqrt(8 / 9 + 0.04))
    assert not a.fallback and not b.fallback and est.strata_covered == 2
    # unfused: B from its one configuration alone (2 s / 24000 -> 6 s), borrowing A's relative variance
    # (2/9) / 2^2 = 1/18: s^2 = (6 / 4)^2 / 18 = 0.125, se^2 = 16 (1 - 1/4) 0.125 = 1.5
    assert b.n_alone == 1 and b.unfused_core_s == pytest.approx(6.0) and b.unfused_se_s == pytest.approx(math.sqrt(1.5))
    assert est.unfused_core_s == pytest.approx(14.0)
    assert est.unfused_se_s == pytest.approx(math.sqrt(8 / 9 + 1.5))
    # fused: the sample's pass cost 1.6 s against 2 s unfused -> phi = 0.4 / (2 (1 - 1/2)) = 0.4.
    # The sweep's 4 passes of 2 hold (1 - 1/2) (8/3 + 16/3 + 2 + 4) = 7 s of unfused cost to share.
    assert est.shared_fraction == pytest.approx(0.4) and math.isnan(est.shared_fraction_se)
    assert est.plan_passes == 4 and est.fused_core_s == pytest.approx(14.0 - 0.4 * 7)


def test_a_stratum_without_measurements_takes_the_overall_rate(tmp_path, points, capsys):
    _hand_store(tmp_path / "s", points, with_b=False)
    est = estimate_from_sample(points, tmp_path / "s")
    a, b = est.strata
    assert b.fallback and b.n_measured == 0 and est.strata_covered == 1
    assert b.rate_s == pytest.approx(4 / 36000) and b.core_s == pytest.approx(8.0)
    assert b.se_s == pytest.approx(8.0 / math.sqrt(18))  # A's relative variance 1/18 on the whole 8 s
    assert est.core_s == pytest.approx(16.0)
    assert math.isnan(est.fused_core_s)  # no fused pass in this sample
    text = "\n".join(format_estimate(est, "DIR", 2))
    assert "1 of 2 strata covered" in text
    assert "ground, alpha > 0, ADS, MPC" in text and "no measured configuration: the overall rate" in text
    assert "fused onto the sweep's 4 passes: not derivable" in text


def test_store_rows_of_other_sweeps_are_ignored_and_an_unfinished_sample_is_flagged(sweep_file, tmp_path, points):
    _hand_store(tmp_path / "s", points)
    (other,) = expand_sweep(load_sweep(_other_sweep(tmp_path)))
    _write(tmp_path / "s", other, 50.0)  # sweeps may share a directory
    ResultStore(tmp_path / "s").write_manifest(load_sweep(sweep_file), points)  # the sample set out to run all 8
    est = estimate_from_sample(points, tmp_path / "s")
    assert est.n_ignored == 1 and est.n_measured == 5 and est.core_s == pytest.approx(13.4)
    assert est.n_planned == 8
    text = "\n".join(format_estimate(est, "DIR", 2))
    assert "1 configurations there are not in this sweep (ignored)" in text
    assert "incomplete sample: 5 of the 8 configurations" in text


def _other_sweep(tmp_path):
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(BASE))
    other = dict(SWEEP, name="other", blocks=[{"name": "ground", "axes": {"constellation.planes": [30]}}])
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(other, sort_keys=False))
    return tmp_path / "other.yaml"


def test_read_sample_timings_refuses_what_is_not_a_results_store(tmp_path, points):
    with pytest.raises(ConfigError, match="no such directory"):
        read_sample_timings(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no results/series in it"):
        read_sample_timings(tmp_path / "empty")
    _write(tmp_path / "untimed", points[0], 1.0, timing=False)
    with pytest.raises(ConfigError, match="no timing.wall_s"):
        read_sample_timings(tmp_path / "untimed")


def test_cli_prints_the_estimate_and_runs_nothing(sweep_file, tmp_path, points, capsys):
    _hand_store(tmp_path / "sample", points)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(sweep_file), "--out", str(out), "--cost-from", str(tmp_path / "sample"),
                     "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert not out.exists()  # --cost-from implies --dry-run
    assert "5 of 8 configurations measured (3 alone, 2 in 1 fused passes), 2 of 2 strata covered" in text
    hours = 13.4 / 3600
    assert f"as measured (fused as the sample ran): {hours:.3g} +- " in text
    assert f"{hours / 2:.3g} h on 2 worker(s)" in text
    assert f"fused onto the sweep's 4 passes: {11.2 / 3600:.3g} +- n/a core-hours" in text
    assert "assumption: one core per worker" in text
    assert "--cost-from" in cli.build_parser()._subparsers._group_actions[0].choices["sweep"].format_help()


@pytest.mark.parametrize("case", ["missing", "not a store", "other sweep"])
def test_cli_bad_cost_dir_is_one_line_and_exit_2(sweep_file, tmp_path, capsys, case):
    target = tmp_path / case.replace(" ", "-")
    if case == "not a store":
        target.mkdir()
        (target / "notes.txt").write_text("hello")
    elif case == "other sweep":
        (p,) = expand_sweep(load_sweep(_other_sweep(tmp_path)))
        _write(target, p, 5.0)
    assert cli.main(["sweep", str(sweep_file), "--dry-run", "--cost-from", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"satqnet sweep: error: --cost-from = '{target}' is invalid: allowed ")
    if case == "other sweep":
        assert "none of the 1 measured configurations there is among its 8" in err
