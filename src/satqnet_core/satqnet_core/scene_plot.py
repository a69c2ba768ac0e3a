"""A still picture of :func:`satqnet_core.scene.build_scene` layers (what RViz/Foxglove show of ``markers``).

Orthographic projection drawn with matplotlib, the same colours and layers as the markers; for
the README and for a look without a ROS display. ``python -m
satqnet_core.scene_plot --out markers.png [--epoch K] [--pair A B]`` draws an
epoch of the baseline.
"""

import argparse
import sys

import numpy as np

from .earth import R_EARTH_M

__all__ = ["plot_scene"]

_DRAW = {"satellites": 5, "stations": 1.0, "cities": 9, "lcc": 30, "city_component": 50}
_RINGS = ("lcc", "city_component")  # highlights drawn as rings around the stations


def _basis(elev_deg, azim_deg):
    """View direction (towards the viewer) and the screen's right/up unit vectors, ECEF."""
    el, az = np.radians(elev_deg), np.radians(azim_deg)
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    return view, right, np.cross(view, right)


def plot_scene(layers, path, elev_deg=40.0, azim_deg=5.0, title=None, zoom=1.15):
    """Write a PNG of the layers in orthographic view from (elev_deg, azim_deg); returns the path.

    Points behind the Earth (or on its far side, for the ground) are not drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    view, right, up = _basis(elev_deg, azim_deg)

    def screen(p):
        return np.column_stack([p @ right, p @ up]) / R_EARTH_M

    def visible(p):
        depth = p @ view
        uv = screen(p)
        return (depth > 0) | (np.hypot(uv[:, 0], uv[:, 1]) > 1.0)

    fig, ax = plt.subplots(figsize=(9, 9), dpi=110, facecolor="#10141c")
    ax.set_facecolor("#10141c")
    for layer in layers:
        pts = np.asarray(layer.points_m, np.float64)
        if layer.kind == "sphere":
            ax.add_patch(Circle((0, 0), layer.scale_m / 2 / R_EARTH_M, color=tuple(layer.colors[0]), zorder=0))
        elif layer.kind == "sphere_list" and len(pts):
            keep = visible(pts)
            uv = screen(pts[keep])
            if layer.name in _RINGS:
                ax.scatter(uv[:, 0], uv[:, 1], facecolors="none", edgecolors=layer.colors[keep][:, :3],
                           linewidths=0.6, s=_DRAW[layer.name], zorder=2)
            else:
                ax.scatter(uv[:, 0], uv[:, 1], c=layer.colors[keep], s=_DRAW.get(layer.name, 4), linewidths=0,
                           zorder=3 if layer.name == "satellites" else 2)
        elif layer.kind == "line_list" and len(pts):
            a, b = pts[0::2], pts[1::2]
            keep = visible(a) & visible(b)
            segs = np.stack([screen(a[keep]), screen(b[keep])], axis=1)
            ax.add_collection(LineCollection(segs, colors=layer.colors[0::2][keep], linewidths=1.0, zorder=1))
        elif layer.kind == "line_strip" and len(pts) > 1:
            uv = screen(pts)
            ax.plot(uv[:, 0], uv[:, 1], color=tuple(layer.colors[0]), lw=2.5, zorder=4)
    lim = 1.2 / zoom
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim + 0.2, lim + 0.2)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        ax.set_title(title, color="#dde3ec")
    fig.savefig(path, facecolor=fig.get_facecolor(), bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv=None):
    from .config import load_config
    from .engine import LinkService
    from .scenario import Scenario
    from .scene import build_scene, pair_stations

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--epoch", type=int, default=0)
    p.add_argument("--pair", nargs=2, metavar="CITY")
    p.add_argument("--set", dest="overrides", action="append", default=[])
    args = p.parse_args(argv)
    sc = Scenario.from_config(load_config(None, args.overrides))
    sat = sc.satellite_ecef_m(args.epoch, args.epoch + 1)[0]
    e = LinkService.from_scenario(sc).edges(sat)
    pair = pair_stations(sc.cities.name, sc.city_station, args.pair or [])
    layers = build_scene(sat, sc.constellation.shell_id, sc.stations.ecef_m, sc.station_cities, e.a, e.b, e.sat,
                         e.rate_hz, (sc.link.min_rate_hz, sc.link.source_rate_hz), pair)
    title = f"markers, epoch {args.epoch}: {sc.n_satellites} satellites, {len(e)} links"
    if args.pair:
        title += f", path {args.pair[0]} - {args.pair[1]}"
    plot_scene(layers, args.out, title=title)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
