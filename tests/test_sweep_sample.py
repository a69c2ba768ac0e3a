"""``satqnet sweep --sample N --seed S``: stratified random subsamples (satqnet_core.sweep.sample).

Strata are (first block, lattice family, shell family, service family); the
hand-made sweep below has 5 of them with 24, 8, 8, 6 and 6 points.
"""

from collections import Counter

import pytest
import yaml

from satqnet_core import cli
from satqnet_core.errors import ConfigError
from satqnet_core.sweep import expand_sweep, load_sweep
from satqnet_core.sweep.sample import _quotas, sample_points, strata, stratum_of

BASE = {"time": {"horizon_s": 60}, "ground": {"land": "none"}, "analysis": {"windows_s": [1, 10]}}
SWEEP = {
    "name": "strata",
    "base": "base.yaml",
    "blocks": [
        # 3 alpha families x 8 (altitude x planes x S): 8 + 8 + 8 -> strata (ground, alpha -1/0/>0, ADS, MPC)
        {"name": "ground", "axes": {"ground.alpha": [-1, 0, 0.8], "constellation.altitude_km": [550, 1200],
                                    "constellation.planes": [20, 40], "constellation.sats_per_plane": [10, 20]}},
        # shell: f_polar 0 (SS) and 0.15 (ADS) over 3 x 2 (planes x S): 6 + 6
        {"name": "shell", "axes": {"constellation.polar_fraction": [0, 0.15], "constellation.planes": [20, 40, 60],
                                   "constellation.sats_per_plane": [10, 20]}},
    ],
}


@pytest.fixture(scope="module")
def points(tmp_path_factory):
    d = tmp_path_factory.mktemp("sample")
    (d / "base.yaml").write_text(yaml.safe_dump(BASE))
    (d / "s.yaml").write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return expand_sweep(load_sweep(d / "s.yaml"))


def test_strata_of_the_hand_sweep(points):
    sizes = {k: len(v) for k, v in strata(points).items()}
    assert sizes == {("ground", "alpha -1", "ADS", "MPC"): 8, ("ground", "alpha 0", "ADS", "MPC"): 8,
                     ("ground", "alpha > 0", "ADS", "MPC"): 8, ("shell", "alpha > 0", "ADS", "MPC"): 6,
                     ("shell", "alpha > 0", "SS", "MPC"): 6}


def test_quotas_one_each_then_proportional():
    # 5 strata, n = 15: one each, then 10 shared by the spare sizes 7, 7, 7, 5, 5 (sum 31):
    # 2.26, 2.26, 2.26, 1.61, 1.61 -> floors 2, 2, 2, 1, 1 (8), the 2 left go to the largest remainders.
    assert _quotas([8, 8, 8, 6, 6], 15).tolist() == [3, 3, 3, 3, 3]
    assert _quotas([8, 8, 8, 6, 6], 5).tolist() == [1, 1, 1, 1, 1]
    assert _quotas([30, 2], 12).tolist() == [11, 1]  # 10 extra: 29/30 * 10 = 9.67 -> 10, 1/30 * 10 -> 0
    assert _quotas([3, 1], 4).tolist() == [3, 1]


def test_sample_is_deterministic_per_seed_and_covers_every_stratum(points):
    a = sample_points(points, 12, seed=7)
    b = sample_points(points, 12, seed=7)
    assert [p.config_hash for p in a] == [p.config_hash for p in b]
    assert len(a) == 12 and len({p.config_hash for p in a}) == 12
    assert {stratum_of(p) for p in a} == set(strata(points))
    # kept in the sweep's order
    order = {p.config_hash: i for i, p in enumerate(points)}
    assert [order[p.config_hash] for p in a] == sorted(order[p.config_hash] for p in a)
    others = {tuple(p.config_hash for p in sample_points(points, 12, seed=s)) for s in range(8)}
    assert len(others) > 1  # the seed matters
    for s in range(8):
        counts = Counter(stratum_of(p) for p in sample_points(points, 12, seed=s))
        assert set(counts) == set(strata(points)) and sum(counts.values()) == 12


def test_sample_sizes_at_the_edges(points):
    assert sample_points(points, len(points), seed=1) == list(points)
    assert sample_points(points, 10 * len(points), seed=1) == list(points)
    assert len(sample_points(points, 5, seed=1)) == 5
    with pytest.raises(ConfigError, match="--sample = 4 is invalid: allowed an integer >= 5"):
        sample_points(points, 4, seed=1)


def test_cli_dry_run_prints_the_sample(tmp_path, capsys):
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(BASE))
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    out = tmp_path / "out"
    assert cli.main(["sweep", str(tmp_path / "s.yaml"), "--out", str(out), "--dry-run", "--sample", "7",
                     "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "sample of 7 out of 36 configurations (5 strata, seed 3)" in text
    assert "sweep strata: 7 configurations" in text
    assert not out.exists()
    assert cli.main(["sweep", str(tmp_path / "s.yaml"), "--dry-run", "--sample", "2"]) == 2
    assert "--sample = 2 is invalid" in capsys.readouterr().err
