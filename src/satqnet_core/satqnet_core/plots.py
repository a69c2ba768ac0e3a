"""Run plots (PNG): connectivity troughs, down-run distributions, station map.

matplotlib runs on the non-interactive Agg backend, so plots render on
machines without a display.
"""

from pathlib import Path

import numpy as np

__all__ = ["plot_timeseries", "plot_down_runs", "plot_station_map", "write_run_plots", "land_mask_grid"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_timeseries(trace, thresholds, path, title=""):
    """LCC and city-pair fraction vs time with threshold lines (paper's troughs figure)."""
    plt = _plt()
    t_min = trace.t_s / 60.0
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for ax, y, name in ((axes[0], trace.city_frac, "connected city-pair fraction"),
                        (axes[1], trace.lcc_frac, "largest-component fraction")):
        ax.plot(t_min, y, lw=0.6, color="tab:blue")
        for th in thresholds:
            ax.axhline(th, lw=0.6, ls="--", color="tab:red", alpha=0.6)
        ax.set_ylabel(name, fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("simulated time since t_start (min)")
    axes[0].set_title(title or "instantaneous connectivity (W = 1 shard)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_down_runs(summary_waits, down_run_lengths, path, window_s):
    """Down-run duration distribution (ECDF) per threshold, city criterion."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for theta, lengths in down_run_lengths.items():
        if len(lengths) == 0:
            continue
        x = np.sort(np.asarray(lengths, dtype=np.float64))
        y = np.arange(1, x.size + 1) / x.size
        ax.step(x, y, where="post", label=f"theta = {theta:g} ({x.size} runs)")
    ax.set_xscale("log")
    ax.set_xlabel("down-run duration (s)")
    ax.set_ylabel("cumulative fraction of down runs")
    ax.set_title(f"down-run durations, city criterion, W = {window_s:g} s", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def land_mask_grid(step_deg=0.5):
    """Land/sea raster from the shipped mask (global-land-mask), no download."""
    from global_land_mask import globe

    lat = np.arange(-90 + step_deg / 2, 90, step_deg)
    lon = np.arange(-180 + step_deg / 2, 180, step_deg)
    lo, la = np.meshgrid(lon, lat)
    return lat, lon, globe.is_land(la, lo)


def plot_station_map(stations, cities, city_station, path, title=""):
    """Stations, cities and the city -> station mapping over land/sea."""
    plt = _plt()
    lat, lon, land = land_mask_grid()
    fig, ax = plt.subplots(figsize=(11, 5.6))
    ax.imshow(land, origin="lower", extent=(-180, 180, -90, 90), cmap="Greys", vmin=-1.5, vmax=2.5,
              interpolation="nearest")
    ax.scatter(stations.lon_deg, stations.lat_deg, s=3, color="tab:blue", label=f"stations ({len(stations.lat_deg)})")
    slat = np.asarray(stations.lat_deg)[city_station]
    slon = np.asarray(stations.lon_deg)[city_station]
    for x0, y0, x1, y1 in zip(cities.lon_deg, cities.lat_deg, slon, slat):
        if abs(x1 - x0) < 180:
            ax.plot([x0, x1], [y0, y1], lw=0.6, color="tab:orange")
    ax.scatter(cities.lon_deg, cities.lat_deg, s=9, marker="*", color="tab:red",
               label=f"cities ({len(cities.lat_deg)})")
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(title or "ground-station lattice and traffic matrix", fontsize=10)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_run_plots(run_dir, trace, scenario, summary):
    """All PNGs of a run directory under ``plots/``; returns their paths."""
    from .waits import down_runs

    out = Path(run_dir) / "plots"
    out.mkdir(parents=True, exist_ok=True)
    thresholds = list(trace.thresholds)
    paths = []
    p = out / "connectivity_timeseries.png"
    plot_timeseries(trace, thresholds, p)
    paths.append(p)
    wi = 0
    lengths = {}
    for ti, th in enumerate(thresholds):
        _, runs = down_runs(trace.up("city", ti, wi))
        lengths[th] = np.asarray(runs) * trace.step_s
    p = out / "down_runs.png"
    plot_down_runs(summary["waits"], lengths, p, float(trace.windows_n[wi] * trace.step_s))
    paths.append(p)
    p = out / "stations_map.png"
    plot_station_map(scenario.stations, scenario.cities, scenario.city_station, p)
    paths.append(p)
    return paths
