"""``satqnet bench [engine|threads|fusion|visibility|scaling|all]``: the performance targets.

Each target is one function in :data:`TARGETS` that takes the resolved
config and the parsed arguments and returns ``(section, rows)``: a dict for
``benchmarks/results.json`` and the target lines (``bench.target_row``) for
the pass/fail table. Another benchmark joins by adding an entry.
"""

import time

from .. import bench
from .args import add_config_args, out_file, preflight

__all__ = ["TARGETS", "register", "cmd_bench"]


def _say(text=""):
    print(text, flush=True)


def _fmt_s(x):
    return f"{x:.2f} s" if x < 100 else f"{x:.0f} s"


def target_engine(cfg, args):
    """Targets 1, 2 and 4, and the fast engine against the reference path."""
    quick = args.quick
    rows = []
    section = {}

    _say("reference path vs fast engine (reduced case)")
    ref = bench.reference_comparison(**({"epochs": 8, "planes": 8, "sats_per_plane": 8} if quick else
                                        {"epochs": 30, "planes": 12, "sats_per_plane": 12}))
    _say(f"  {ref['n_satellites']} satellites, {ref['n_stations']} stations, {ref['epochs']} epochs, windows "
         f"{ref['windows_n']}: reference {ref['reference_ms_per_epoch']:.1f} ms/epoch; fast "
         f"{ref['fast_short_ms_per_epoch']:.3f} ms/epoch over the same epochs (x{ref['speedup_short']:.0f}, its set-up "
         f"included), {ref['fast_ms_per_epoch']:.4f} ms/epoch steady over {ref['fast_epochs']} epochs "
         f"(x{ref['speedup']:.0f}); identical metrics: {ref['identical']}")
    rows.append(bench.target_row("dense reference pass vs fast engine, per epoch (steady)", ref["speedup"],
                                 bench.REFERENCE_SPEEDUP_MIN, "x", ref["speedup"] >= bench.REFERENCE_SPEEDUP_MIN,
                                 f"x{ref['speedup_short']:.0f} with the fast run's set-up in {ref['epochs']} epochs",
                                 at_least=True))
    section["reference_comparison"] = ref

    n_base = 1800 if quick else None
    _say("target 1: baseline" + (f" ({n_base} epochs, projected to the full horizon)" if n_base else ""))
    base = bench.run_target(cfg, n_base, per_epoch=True)
    pe = base["per_epoch_path"]
    _say(f"  {base['n_satellites']} satellites, {base['n_stations']} stations, {base['epochs_run']} epochs: build "
         f"{_fmt_s(base['build_s'])}, engine {_fmt_s(base['engine_s'])} ({base['ms_per_epoch']:.3f} ms/epoch), "
         f"statistics {_fmt_s(base['statistics_s'])}")
    _say(f"  per-epoch path (ms/epoch): orbit {pe['orbit_ms']:.3f} (numpy {pe['orbit_numpy_ms']:.3f}), "
         f"LinkService.edges {pe['edges_ms']:.3f}, Connectivity.push {pe['push_ms']:.3f}")
    proj = base["projected_total_s"]
    rows.append(bench.target_row("1 baseline 4 h: engine + statistics", proj, bench.BASELINE_LIMIT_S, "s",
                                 proj <= bench.BASELINE_LIMIT_S,
                                 "projected from a shorter run" if n_base else f"build {base['build_s']:.1f} s apart"))
    section["baseline"] = base

    n_max = 120 if quick else None
    _say("target 2: paper maximum 360 x 60 at 1400 km, T = 7" + (f" ({n_max} epochs, projected)" if n_max else ""))
    pmax = bench.run_target_isolated(bench.override_config(cfg, bench.PAPER_MAX_OVERRIDES), n_max)
    _say(f"  {pmax['n_satellites']} satellites, {pmax['n_stations']} stations, {pmax['epochs_run']} epochs: engine "
         f"{_fmt_s(pmax['engine_s'])} ({pmax['ms_per_epoch']:.2f} ms/epoch), statistics "
         f"{_fmt_s(pmax['statistics_s'])}, peak RSS {pmax['peak_rss_gib']:.2f} GiB")
    proj = pmax["projected_total_s"]
    rows.append(bench.target_row("2 paper maximum: engine + statistics", proj, bench.PAPER_MAX_LIMIT_S, "s",
                                 proj <= bench.PAPER_MAX_LIMIT_S, "projected from a shorter run" if n_max else ""))
    rows.append(bench.target_row("2 paper maximum: peak memory", pmax["peak_rss_gib"], bench.PAPER_MAX_MEMORY_GIB,
                                 "GiB", pmax["peak_rss_gib"] <= bench.PAPER_MAX_MEMORY_GIB,
                                 "peak RSS of the run's own process"))
    section["paper_max"] = pmax

    n_win = 600 if quick else 1800
    _say(f"target 4: window statistics cost ({n_win} epochs of baseline edges)")
    win = bench.window_benchmark(epochs=n_win, cfg=cfg)
    for c in win["cases"]:
        _say(f"  windows {c['windows_n']} epochs: Connectivity.push {c['ms_per_epoch']:.4f} ms/epoch")
    t10, t4h, tall = (c["ms_per_epoch"] for c in win["cases"])
    worst = max(t4h, tall) / t10
    rows.append(bench.target_row("4 window cost: max(4 h, all five) / 10 s", worst, bench.WINDOW_COST_TOLERANCE, "x",
                                 worst <= bench.WINDOW_COST_TOLERANCE, "10 % timing noise allowed"))
    section["windows"] = win
    return section, rows


def target_visibility(cfg, args):
    """Target 3: visible pairs on satgenpy's case."""
    _say("target 3: visibility alone, satgenpy's case (72 x 22 at 550 km, 100 stations, z_max 57 deg)")
    vis = bench.visibility_benchmark(epochs=200 if args.quick else 2000)
    _say(f"  {vis['pairs_per_epoch']:.0f} visible pairs/epoch: {vis['visibility_s_per_epoch'] * 1e6:.1f} us/epoch "
         f"(+ orbit {vis['orbit_s_per_epoch'] * 1e6:.1f} us); satgenpy {vis['satgenpy_s_per_epoch']:.2f} s/epoch "
         f"-> x{vis['speedup']:.3g}; equal to the dense reference: {vis['identical']}")
    row = bench.target_row("3 visibility vs satgenpy (speed-up)", vis["speedup"], bench.VISIBILITY_SPEEDUP_TARGET,
                           "x", vis["speedup"] >= bench.VISIBILITY_SPEEDUP_TARGET,
                           f"x{vis['speedup_with_orbit']:.3g} with propagation")
    return {"visibility": vis}, [row]


def target_scaling(cfg, args):
    """Target 5: the scaling table and its log-log plot."""
    quick = args.quick
    n_sats = (500, 2500, 10000) if quick else bench.SCALING_N_SATS
    n_st = (300, 3000) if quick else bench.SCALING_N_STATIONS
    epochs = 20 if quick else 60
    _say(f"target 5: scaling, {len(n_sats) * len(n_st)} cases of {epochs} epochs (ADS 550 km, alpha = -1 lattice)")
    _say(f"  {'N_sat':>6} {'N':>5} {'epochs/s':>9} {'ms/epoch':>9} {'visible':>8} {'raw edges':>9} "
         f"{'edges':>6} {'ns/(vis+raw)':>12}")

    def show(r):
        ns = r["ns_per_pair_or_edge"]
        _say(f"  {r['n_satellites']:>6} {r['n_stations']:>5} {r['epochs_per_s']:>9.0f} {r['ms_per_epoch']:>9.3f} "
             f"{r['visible_pairs_per_epoch']:>8.0f} {r['raw_edges_per_epoch']:>9.0f} {r['edges_per_epoch']:>6.0f} "
             f"{ns if ns is not None else float('nan'):>12.1f}")

    rows = bench.scaling_table(n_sats, n_st, epochs=epochs, progress=show)
    model = bench.fit_cost_model(rows)
    if model:
        _say(f"  least squares: {model['per_visible_pair_ns']:.1f} ns per visible pair, "
             f"{model['per_raw_edge_ns']:.1f} ns per raw edge, {model['per_satellite_ns']:.1f} ns per satellite, "
             f"{model['per_station_ns']:.1f} ns per station; residual median "
             f"{100 * model['median_relative_residual']:.0f} %, max {100 * model['max_relative_residual']:.0f} %")
    bench.plot_scaling(rows, args.plot)
    _say(f"  plot -> {args.plot}")
    ok = model is not None and model["median_relative_residual"] <= 0.25
    row = bench.target_row("5 scaling ~ linear in visible pairs + edges (median residual)",
                           model["median_relative_residual"] if model else None, 0.25, "", ok,
                           "least-squares fit of ms/epoch, see results.json")
    return {"scaling": {"epochs": epochs, "rows": rows, "cost_model": model}}, [row]


def target_threads(cfg, args):
    """Issue 13: the engine on 2 threads against 1 (the previous path), same run, same scenario."""
    n = 1800 if args.quick else None
    _say("engine threads: 1 (previous fused path) vs 2, alternating" + (f" ({n} epochs)" if n else ""))
    res = bench.thread_scaling(cfg, (1, 2), n_epochs=n)
    for k, r in res["runs"].items():
        _say(f"  {k} thread(s): wall {_fmt_s(r['wall_s'])}, CPU {_fmt_s(r['cpu_s'])}, "
             f"x{res['ratio_vs_1'][k]:.2f} vs 1")
    _say(f"  identical traces: {res['identical']}; load average {res['load_average_start']} -> "
         f"{res['load_average_end']}")
    ratio = res["ratio_vs_1"]["2"]
    row = bench.target_row("engine, 2 threads vs 1 (same run)", ratio, bench.THREAD_RATIO_TARGET, "x",
                           ratio >= bench.THREAD_RATIO_TARGET and res["identical"],
                           f"load {res['load_average_start'][0]:.1f} on {bench.machine_info()['cpu_count']} CPUs",
                           at_least=True)
    return {"threads": res}, [row]


def target_fusion(cfg, args):
    """Issue 13: the paper's six service variants of one geometry, fused against separate runs."""
    n = 600 if args.quick else 3600
    _say(f"sweep fusion: BPC T=2, MPC T=3..7 on the config's geometry ({n} epochs), separate vs fused")
    res = bench.fusion_benchmark(cfg, n_epochs=n)
    for k in ("separate", "fused"):
        _say(f"  {k}: wall {_fmt_s(res[k]['wall_s'])}, CPU {_fmt_s(res[k]['cpu_s'])}")
    _say(f"  CPU x{res['cpu_ratio']:.2f}, wall x{res['wall_ratio']:.2f}; identical summaries: {res['identical']}")
    row = bench.target_row("sweep fusion, 6 service variants: CPU separate / fused", res["cpu_ratio"], 1.0, "x",
                           res["cpu_ratio"] > 1.0 and res["identical"], "same-run ratio; no issue target",
                           at_least=True)
    return {"fusion": res}, [row]


TARGETS = {
    "engine": target_engine,
    "threads": target_threads,
    "fusion": target_fusion,
    "visibility": target_visibility,
    "scaling": target_scaling,
}


def cmd_bench(args):
    """Run the selected benchmarks, print the targets, write results.json (and the plot)."""
    from ..config import load_config

    cfg = load_config(args.config, args.overrides)
    preflight(cfg, args, "bench")
    out_file(args.out)
    out_file(args.plot, "--plot")
    names = list(TARGETS) if args.target == "all" else [args.target]
    info = bench.machine_info()
    _say(f"satqnet bench {' '.join(names)}{' --quick' if args.quick else ''}: {info['cpu_count']} CPUs, "
         f"load average {info['load_average']} (one core used but by `threads`; timings are wall clock)")
    t0 = time.perf_counter()
    _say(f"kernels loaded in {bench.warm_up():.1f} s")
    sections = {}
    rows = []
    for name in names:
        sec, r = TARGETS[name](cfg, args)
        sections.update(sec)
        rows.extend(r)
    info_end = bench.machine_info()
    _say()
    _say(f"{'target':<58} {'measured':>10} {'limit':>8}  result")
    for r in rows:
        m = r["measured"]
        lim = r["limit"]
        mtxt = "-" if m is None else (f"{m:.3g}" if abs(m) < 1e4 else f"{m:.3e}")
        ltxt = f"{'>=' if r.get('at_least') or r['target'].startswith('3') else '<='} {lim:g}"
        _say(f"{r['target']:<58} {mtxt:>10} {ltxt:>8}  {'PASS' if r['pass'] else 'FAIL'}"
             + (f"  ({r['note']})" if r["note"] else ""))
    wall = time.perf_counter() - t0
    _say(f"bench wall {wall:.0f} s; load average at the end {info_end['load_average']}")
    previous = bench.read_results(args.out).get("targets", [])
    keep = [p for p in previous if not any(p["target"] == r["target"] for r in rows)]
    sections["targets"] = keep + rows
    sections["machine"] = {**info, "load_average_end": info_end["load_average"], "quick": bool(args.quick),
                           "bench_wall_s": wall}
    bench.write_results(args.out, sections)
    _say(f"results -> {args.out}")
    return 0


def register(subparsers):
    """Add the ``bench`` verb."""
    p = subparsers.add_parser("bench", help="measure the engine against its performance targets")
    add_config_args(p)
    p.add_argument("target", nargs="?", default="all", choices=list(TARGETS) + ["all"],
                   help="which benchmark (default all); the engine targets use --config/--set")
    p.add_argument("--quick", action="store_true", help="shorter runs (about a minute), figures projected")
    p.add_argument("--out", default="benchmarks/results.json", help="results file (sections merged)")
    p.add_argument("--plot", default="benchmarks/scaling.png", help="scaling plot (PNG)")
    p.set_defaults(func=cmd_bench)

