"""Sweep fusion: configurations that differ only in ``service.*`` and ``analysis.*`` share one pass.

Such configurations have the same satellites, stations, link and epochs, so
the positions, the visibility test and the sorted visible lists are the
same for all of them. :func:`run_fused` computes those once per epoch (the
visible pairs of every satellite, sorted by range and station id, as
``LinkService.visible_pairs``; :func:`satqnet_core.kernels.visible_block`),
then derives each *service variant*'s service sets from them
(:func:`satqnet_core.kernels.variant_edges_block`: the
T nearest, or the hub and its T-1 nearest neighbours, exactly as the
single-run kernel picks them), builds its edges, and feeds one window forest
per configuration (analysis variants have their own windows and thresholds).
Every summary is the one ``run_config`` gives for the configuration alone
(tests/test_sweep_fusion.py).

:func:`plan_groups` is the planner: it groups a sweep's points by
:func:`fusion_key`; :func:`fused_cost` is what ``--dry-run`` reports.
"""

import copy
import json
import time

import numpy as np

__all__ = ["FUSED_KEYS", "fusion_key", "service_key", "plan_groups", "fused_cost", "run_fused", "fused_task",
           "FusedGroup"]

# config sections whose values a fused pass may differ in
FUSED_KEYS = ("service", "analysis")


def fusion_key(cfg):
    """The part of a resolved config a fused pass shares: everything but ``service`` and ``analysis``."""
    return json.dumps({k: v for k, v in cfg.items() if k not in FUSED_KEYS}, sort_keys=True, default=str)


def service_key(cfg):
    """Configurations with the same key share one edge builder."""
    return json.dumps(cfg["service"], sort_keys=True, default=str)


def plan_groups(points, max_group=64):
    """The points grouped for fused passes: same :func:`fusion_key`, first-seen order, at most ``max_group``."""
    groups = {}
    for p in points:
        groups.setdefault(fusion_key(p.cfg), []).append(p)
    out = []
    for members in groups.values():
        for i in range(0, len(members), max(1, int(max_group))):
            out.append(members[i:i + max(1, int(max_group))])
    return out


def fused_cost(points, max_group=64):
    """What ``--dry-run`` prints: passes, shared satellite-epochs, edge builders and forests."""
    groups = plan_groups(points, max_group)
    shared = sum(g[0].cost for g in groups)
    builders = sum(len({service_key(p.cfg) for p in g}) for g in groups)
    return {"passes": len(groups), "satellite_epochs": float(shared), "edge_builders": builders,
            "forests": len(points), "separate_satellite_epochs": float(sum(p.cost for p in points))}


class FusedGroup:
    """A group of :func:`plan_groups` as the backends take a point.

    ``cfg`` is what :func:`fused_task` gets: the configs and the engine
    threads of the worker (None: its ``SATQNET_THREADS`` or every core);
    ``config_hash`` (a task name) and ``cost`` (a priority) cover the group.
    """

    def __init__(self, points, threads=None):
        self.points = list(points)
        self.cfg = {"configs": [p.cfg for p in self.points], "threads": threads}
        n = len(self.points)
        self.config_hash = self.points[0].config_hash + (f"-fused{n}" if n > 1 else "")
        self.cost = sum(p.cost for p in self.points)

    def results(self, result):
        """One result per point: a backend's ``{"error": ...}`` for a lost task counts for each."""
        return result if isinstance(result, list) else [result] * len(self.points)


def fused_task(group_cfg, cities_bytes):
    """Worker entry point of a :class:`FusedGroup`: one result dict per config, never raises.

    One config runs as ``runner._task`` does (on the group's engine
    threads); several run in one :func:`run_fused` pass, each one alone
    (``runner._task``) if that pass fails.
    """
    import os

    from . import runner

    cfgs = group_cfg["configs"]
    if group_cfg.get("threads"):
        os.environ["SATQNET_THREADS"] = str(int(group_cfg["threads"]))  # this worker process's engine

    if len(cfgs) == 1:
        return [runner._task(cfgs[0], cities_bytes)]
    try:
        cfgs = copy.deepcopy(cfgs)
        if cities_bytes is not None:
            for cfg in cfgs:
                cfg["traffic"]["cities_path"] = runner._local_cities_path(cfg, cities_bytes)
        return [{"summary": r.summary, "timing": r.timing} for r in run_fused(cfgs)]
    except Exception:  # each config then runs alone and records its own error
        return [runner._task(cfg, cities_bytes) for cfg in cfgs]


class _Block:
    """Growable CSR arrays of one block (``grow`` keeps what they hold)."""

    def __init__(self, n_epochs, **sizes_dtypes):
        self.off = np.zeros(n_epochs + 1, np.int64)
        self._spec = sizes_dtypes
        for name, (size, dtype) in sizes_dtypes.items():
            setattr(self, name, np.zeros(size, dtype))

    def grow(self, *names):
        for name in names:
            old = getattr(self, name)
            new = np.zeros(2 * old.shape[0], old.dtype)
            new[:old.shape[0]] = old
            setattr(self, name, new)


class _Variant:
    """One service variant's edge state (service sets, rings, hash table) and its block of edges."""

    def __init__(self, scenario, n_sat, n_st, skin_rad, block_epochs):
        from ..kernels import POLICY_BPC, POLICY_MPC, EdgeBuffers, VisibilityCache, link_args

        policy = POLICY_MPC if scenario.policy == "mpc" else POLICY_BPC
        t = int(scenario.terminals)
        self.vc = VisibilityCache(n_sat, 4, skin_rad, t)
        self.eb = EdgeBuffers(n_st, n_sat, policy, t)
        self.lk = link_args(scenario.link, policy, t, scenario.hub_nearest)
        self.args = (self.vc.args(), self.lk, self.eb.args())
        cap = block_epochs * max(64, 4 * n_st)
        self.edges = _Block(block_epochs, a=(cap, np.int32), b=(cap, np.int32), r=(cap, np.float64))


class _Member:
    """One configuration's forest and series."""

    def __init__(self, scenario, variant):
        from ..engine import Connectivity, _ForestState
        from ..kernels import TraceArgs

        self.scenario = scenario
        self.variant = variant
        self.conn = Connectivity.from_scenario(scenario)
        f = self.conn.forest
        self.fs = _ForestState(f)
        self.tr = TraceArgs(S=self.conn.S, E=self.conn.E, n_edges=self.conn.n_edges, inst_pairs=f.inst_pairs,
                            inst_lcc=f.inst_lcc, win_pairs=f.win_pairs, win_lcc=f.win_lcc, accum=f.accum)


def run_fused(cfgs, block_epochs=64):
    """Run configurations that share their :func:`fusion_key` in one pass.

    Parameters
    ----------
    cfgs : list of dict
        Resolved configs, equal but for ``service`` and ``analysis``.
    block_epochs : int
        Epochs per kernel call (the visible lists of a block are held for all variants).

    Returns
    -------
    list of RunResult
        In the order of ``cfgs``; each summary equal to ``run_config``'s
        for that config alone. ``timing`` has run_config's keys; the shared
        engine time is split evenly over the configurations.
    """
    from ..engine import LinkService, _station_use_chunk, fast_orbit_matches, orbit_elements
    from ..kernels import (
        STATUS_CANDIDATES_FULL,
        STATUS_EDGES_FULL,
        VisibilityCache,
        forest_block,
        link_args,
        variant_edges_block,
        visible_block,
    )
    from ..run import RunResult
    from ..scenario import Scenario

    if not cfgs:
        return []
    keys = {fusion_key(c) for c in cfgs}
    if len(keys) != 1:
        raise ValueError("run_fused: the configurations differ outside service.* and analysis.*")
    t0 = time.perf_counter()
    scenarios = [Scenario.from_config(copy.deepcopy(c)) for c in cfgs]
    t_scn = time.perf_counter() - t0
    t1 = time.perf_counter()
    base = scenarios[0]
    link = LinkService.from_scenario(base)
    st = link._st
    st_t = st.args()
    n_sat, n_st, K = base.n_satellites, st.n, base.n_epochs
    variants = {}
    members = []
    for scn, cfg in zip(scenarios, cfgs):
        key = service_key(cfg)
        if key not in variants:
            variants[key] = _Variant(scn, n_sat, n_st, link.skin_rad, max(1, int(block_epochs)))
        members.append(_Member(scn, variants[key]))
    block = max(1, int(block_epochs))
    vis = VisibilityCache(n_sat, link._cache.capacity, link.skin_rad, None)
    orbit = orbit_elements(base)
    orbit_t = orbit.args()
    fast = fast_orbit_matches(base, orbit)
    counters = np.zeros(8, np.int64)
    pos = np.zeros((n_sat, 3))
    no_block = np.zeros((0, n_sat, 3))
    cap = block * max(64, 2 * n_sat)
    seen = _Block(block, sat=(cap, np.int32), id=(8 * cap, np.int32), rng=(8 * cap, np.float64),
                  cz=(8 * cap, np.float64), sel_off=(cap + 1, np.int64))
    step = float(base.step_s)
    t_setup = time.perf_counter() - t1
    for k0 in range(0, K, block):
        k1 = min(K, k0 + block)
        pos_block = no_block if fast else np.ascontiguousarray(base.satellite_ecef_m(k0, k1))
        # every visible pair of the block, once for all variants
        seen.off[0] = 0
        seen.sel_off[0] = 0
        k = k0
        while k < k1:
            vis_lk = link_args(base.link, 0, vis.capacity, False, min_visible=1)
            given = no_block if fast else pos_block[k - k0:]
            k, status = visible_block(k, k1, step, fast, orbit_t, pos, given, st_t, vis.args(), vis_lk, counters,
                                      seen.off[k - k0:], seen.sat, seen.sel_off, seen.id, seen.rng, seen.cz)
            if status == STATUS_EDGES_FULL:
                seen.grow("sat", "sel_off", "id", "rng", "cz")
            elif status == STATUS_CANDIDATES_FULL:
                vis = vis.grown()
            elif status:
                raise RuntimeError(f"unexpected kernel status {status}")
        for v in variants.values():
            e = v.edges
            e.off[0] = 0
            k = k0
            while k < k1:
                k, status = variant_edges_block(k, k1, st_t, seen.off[k - k0:], seen.sat, seen.sel_off, seen.id,
                                                seen.rng, seen.cz, *v.args, e.off[k - k0:], e.a, e.b, e.r)
                if status:
                    e.grow("a", "b", "r")
        for m in members:
            e = m.variant.edges
            forest_block(k0, k1, e.off, e.a, e.b, e.r, m.fs.args, m.tr)
            _station_use_chunk(k0, k1, e.off, e.a, e.b, m.fs.args.st_cities, m.conn.station_use.args())
            m.conn.forest.mark_filled(k1)
    engine_s = (time.perf_counter() - t1 - t_setup) / len(members)
    results = []
    for m in members:
        trace = m.conn.trace({"setup_s": t_setup / len(members), "engine_s": engine_s,
                              "total_s": t_setup / len(members) + engine_s, "fast_orbit": 1.0 if fast else 0.0,
                              "threads": 1.0})
        r = RunResult.from_trace(m.scenario, trace)
        r.timing = {**{k: float(v) for k, v in trace.timing.items()}, "scenario_s": t_scn / len(members),
                    **r.timing}
        r.timing["wall_s"] = r.timing["scenario_s"] + r.timing["total_s"] + r.timing["statistics_s"]
        results.append(r)
    return results
