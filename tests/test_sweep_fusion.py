"""Sweep fusion (sweep/fusion.py): one shared pass gives every configuration's own results."""

import numpy as np
import pytest

from satqnet_core.config import load_config
from satqnet_core.run import run_config
from satqnet_core.sweep.fusion import fused_cost, fusion_key, plan_groups, run_fused

BASE = ["time.horizon_s=90", "analysis.windows_s=[1,10,60]", "constellation.planes=24", "ground.land=none"]
VARIANTS = [
    [],
    ["service.policy=bpc", "service.terminals=2"],
    ["service.policy=mpc", "service.terminals=3"],
    ["service.policy=mpc", "service.terminals=5", "service.neighborhood=hub_nearest"],
    ["service.policy=bpc", "service.terminals=4", "service.neighborhood=hub_nearest"],
    ["analysis.windows_s=[1,30]", "analysis.thresholds=[0.5,0.75]"],
    ["service.terminals=6", "analysis.windows_s=[1,5,90]"],
]
TRACE_FIELDS = ("lcc_frac", "city_frac", "S", "E", "n_edges", "win_pairs", "win_lcc", "accum")


def _no_timing(summary):
    return {k: v for k, v in summary.items() if k != "timing"}


@pytest.mark.parametrize("extra", [[], ["constellation.altitude_km=1400", "ground.d_eq_km=1500"]])
def test_fused_pass_gives_each_configuration_its_own_run(extra):
    cfgs = [load_config(overrides=BASE + extra + v) for v in VARIANTS]
    assert len({fusion_key(c) for c in cfgs}) == 1
    fused = run_fused(cfgs, block_epochs=16)
    assert len(fused) == len(cfgs)
    for cfg, got in zip(cfgs, fused):
        alone = run_config(cfg, threads=1)
        for name in TRACE_FIELDS:
            np.testing.assert_array_equal(getattr(got.trace, name), getattr(alone.trace, name), err_msg=name)
        assert _no_timing(got.summary) == _no_timing(alone.summary)
        assert list(got.timing) == list(alone.timing)  # the same series columns


def test_run_fused_refuses_configurations_that_differ_in_geometry():
    cfgs = [load_config(overrides=BASE), load_config(overrides=BASE + ["constellation.planes=12"])]
    with pytest.raises(ValueError, match="differ outside service"):
        run_fused(cfgs)


class _Point:
    def __init__(self, cfg):
        self.cfg = cfg
        self.cost = 10.0
        self.config_hash = "h"


def test_planner_groups_by_everything_but_service_and_analysis():
    a = [load_config(overrides=BASE + v) for v in VARIANTS[:3]]
    b = [load_config(overrides=BASE + ["constellation.planes=12"] + v) for v in VARIANTS[:2]]
    points = [_Point(c) for c in (a[0], b[0], a[1], b[1], a[2])]
    groups = plan_groups(points)
    assert [[points.index(p) for p in g] for g in groups] == [[0, 2, 4], [1, 3]]
    assert [len(g) for g in plan_groups(points, max_group=2)] == [2, 1, 2]
    cost = fused_cost(points)
    assert cost == {"passes": 2, "satellite_epochs": 20.0, "edge_builders": 5, "forests": 5,
                    "separate_satellite_epochs": 50.0}


def test_sweep_fuses_points_and_writes_the_separate_runs_parts(tmp_path, capsys):
    import pandas as pd
    import yaml

    from satqnet_core import cli
    from satqnet_core.sweep import ResultStore, expand_sweep, load_sweep, read_results, run_sweep
    from satqnet_core.sweep import run_config as sweep_run_config

    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({"time": {"horizon_s": 60}, "constellation": {"planes": 12, "sats_per_plane": 20},
                                    "ground": {"land": "none", "regions": [[30, 60, -10, 40]]},
                                    "analysis": {"thresholds": [0.3, 0.9], "windows_s": [1, 10]}}))
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"name": "fuse", "base": str(base), "blocks": [
        {"name": "svc", "axes": {"service.policy": ["bpc", "mpc"], "service.terminals": [2, 4],
                                 "constellation.planes": [12, 16]}},
        {"name": "win", "set": {"analysis.windows_s": [1, 30]}, "axes": {"service.terminals": [3]}}]}))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "dry"), "--dry-run"]) == 0
    assert "fused: 2 passes" in capsys.readouterr().out
    spec = load_sweep(path)
    points = expand_sweep(spec)
    fused_out, alone_out = tmp_path / "fused", tmp_path / "alone"
    outcome = run_sweep(points, fused_out, spec=spec, workers=2, progress=False)
    assert (outcome.done, outcome.failed) == (len(points), 0)
    alone = ResultStore(alone_out)
    alone.prepare()
    for p in points:
        alone.write_success(p, sweep_run_config(p.cfg))
    a, b = read_results(fused_out), read_results(alone_out)
    for table in ("series", "waits"):
        assert list(a[table].columns) == list(b[table].columns)  # the same layout
        cols = [c for c in a[table].columns if not c.startswith(("timing.", "traffic.cities_path"))]
        keys = [c for c in ("config_hash", "criterion", "threshold", "window_s") if c in cols]
        pd.testing.assert_frame_equal(a[table][cols].sort_values(keys).reset_index(drop=True),
                                      b[table][cols].sort_values(keys).reset_index(drop=True))


def test_fused_block_arrays_grow_from_any_size(monkeypatch):
    from satqnet_core.sweep import fusion

    init = fusion._Block.__init__

    def tiny(self, n_epochs, **sizes_dtypes):
        init(self, n_epochs, **{k: (3, dt) for k, (_, dt) in sizes_dtypes.items()})

    monkeypatch.setattr(fusion._Block, "__init__", tiny)
    cfgs = [load_config(overrides=BASE + ["time.horizon_s=20", "analysis.windows_s=[1,10]"] + v) for v in VARIANTS[:4]]
    for cfg, got in zip(cfgs, run_fused(cfgs, block_epochs=7)):
        assert _no_timing(got.summary) == _no_timing(run_config(cfg, threads=1).summary)


def test_fused_task_uses_the_groups_threads_and_falls_back_to_single_runs(monkeypatch):
    from satqnet_core.sweep.fusion import FusedGroup, fused_task

    monkeypatch.setenv("SATQNET_THREADS", "1")  # restored after the test
    short = BASE + ["time.horizon_s=10", "analysis.windows_s=[1,10]"]
    cfg = load_config(overrides=short)
    assert FusedGroup([_Point(cfg)], 3).cfg == {"configs": [cfg], "threads": 3}
    (one,) = fused_task({"configs": [cfg], "threads": 3}, None)
    assert one["timing"]["threads"] == 3.0
    # a group that cannot fuse (different geometry): each config alone, none lost
    other = load_config(overrides=short + ["constellation.planes=12"])
    got = fused_task({"configs": [cfg, other], "threads": 1}, None)
    assert [_no_timing(g["summary"]) for g in got] == [_no_timing(run_config(c, threads=1).summary)
                                                       for c in (cfg, other)]
