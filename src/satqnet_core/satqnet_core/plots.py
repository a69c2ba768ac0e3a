"""Run plots (PNG): connectivity troughs, down-run distributions, station map.

Figures are plain :class:`matplotlib.figure.Figure` objects rendered by the
Agg canvas: no pyplot state, no display needed. matplotlib is imported on
the first plot only, so runs with ``--no-plots`` never pay for it.
"""

from pathlib import Path

import numpy as np

__all__ = [
    "plot_timeseries",
    "plot_down_runs",
    "plot_station_map",
    "write_run_plots",
    "land_mask_grid",
    "minmax_decimate",
]

_DPI = 110


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def minmax_decimate(x, y, n_columns):
    """Points of a line that keep its min and max in each of ``n_columns`` equal runs of samples.

    Drawn at ``n_columns`` pixels or fewer, the decimated line covers the same
    pixels as the full one (the envelope of every column is kept, in time
    order), at 2 points per column instead of ``len(y) / n_columns``.

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,)
        Samples in drawing order.
    n_columns : int
        Number of runs (>= 1), e.g. the plot's width in pixels.

    Returns
    -------
    x, y : numpy.ndarray
        The kept samples (first and last included); the input itself when
        ``n <= 2 * n_columns`` or ``y`` has non-finite values. O(n).
    """
    x = np.asarray(x)
    y = np.asarray(y)
    n = y.size
    n_columns = max(1, int(n_columns))
    if n <= 2 * n_columns or not np.all(np.isfinite(y)):
        return x, y
    per = -(-n // n_columns)
    n_full = n // per
    idx = [np.array([0, n - 1])]
    if n_full:
        cols = y[:n_full * per].reshape(n_full, per)
        base = np.arange(n_full) * per
        idx += [base + cols.argmin(axis=1), base + cols.argmax(axis=1)]
    if n_full * per < n:
        tail = y[n_full * per:]
        idx += [np.array([n_full * per + tail.argmin(), n_full * per + tail.argmax()])]
    keep = np.unique(np.concatenate(idx))
    return x[keep], y[keep]


def plot_timeseries(trace, thresholds, path, title=""):
    """LCC and city-pair fraction vs time with threshold lines (paper's troughs figure).

    Lines are min/max-decimated to the figure's pixel width (:func:`minmax_decimate`).
    """
    figsize = (10, 5.5)
    fig = _figure(figsize)
    axes = fig.subplots(2, 1, sharex=True)
    fig.subplots_adjust(left=0.08, right=0.985, top=0.94, bottom=0.09, hspace=0.08)
    t_min = np.asarray(trace.t_s, dtype=np.float64) / 60.0
    n_px = int(figsize[0] * _DPI)
    for ax, y, name in ((axes[0], trace.city_frac, "connected city-pair fraction"),
                        (axes[1], trace.lcc_frac, "largest-component fraction")):
        ax.plot(*minmax_decimate(t_min, np.asarray(y, dtype=np.float64), n_px), lw=0.6, color="tab:blue")
        for th in thresholds:
            ax.axhline(th, lw=0.6, ls="--", color="tab:red", alpha=0.6)
        ax.set_ylabel(name, fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    if t_min.size:
        axes[1].set_xlim(t_min[0], t_min[-1])
    axes[1].set_xlabel("simulated time since t_start (min)")
    axes[0].set_title(title or "instantaneous connectivity (W = 1 shard)", fontsize=10)
    fig.savefig(path, dpi=_DPI)


def plot_down_runs(summary_waits, down_run_lengths, path, window_s):
    """Down-run duration distribution (ECDF) per threshold, city criterion."""
    fig = _figure((7, 4.5))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.11, right=0.97, top=0.93, bottom=0.12)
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
    fig.savefig(path, dpi=_DPI)


def land_mask_grid(step_deg=None):
    """Land fraction raster of the shipped 1 km mask (global-land-mask), no download.

    Derived once per ``step_deg`` (default :data:`landmask.RASTER_STEP_DEG`)
    and kept in the disk cache, see :func:`landmask.land_fraction_raster`.

    Returns
    -------
    lat_deg, lon_deg : numpy.ndarray
        Cell-centre latitudes (ascending) and longitudes, degrees.
    land : numpy.ndarray, shape (lat, lon)
        Land fraction in [0, 1].
    """
    from . import landmask

    return landmask.land_fraction_raster(landmask.RASTER_STEP_DEG if step_deg is None else step_deg)


def plot_station_map(stations, cities, city_station, path, title=""):
    """Stations, cities and the city -> station mapping over land/sea."""
    lat, lon, land = land_mask_grid()
    fig = _figure((11, 5.6))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.06, right=0.985, top=0.94, bottom=0.09)
    ax.imshow(land, origin="lower", extent=(-180, 180, -90, 90), cmap="Greys", vmin=-1.5, vmax=2.5,
              interpolation="nearest")
    ax.scatter(stations.lon_deg, stations.lat_deg, s=3, color="tab:blue", label=f"stations ({len(stations.lat_deg)})")
    slat = np.asarray(stations.lat_deg)[city_station]
    slon = np.asarray(stations.lon_deg)[city_station]
    from matplotlib.collections import LineCollection

    clon = np.asarray(cities.lon_deg, dtype=np.float64)
    clat = np.asarray(cities.lat_deg, dtype=np.float64)
    short = np.abs(slon - clon) < 180  # links across the date line would span the map
    segments = np.stack([np.column_stack([clon, clat]), np.column_stack([slon, slat])], axis=1)[short]
    ax.add_collection(LineCollection(segments, linewidths=0.6, colors="tab:orange", zorder=2))
    ax.scatter(cities.lon_deg, cities.lat_deg, s=9, marker="*", color="tab:red",
               label=f"cities ({len(cities.lat_deg)})")
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(title or "ground-station lattice and traffic matrix", fontsize=10)
    ax.legend(loc="lower left", fontsize=8)
    fig.savefig(path, dpi=_DPI)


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
