"""A still picture of :func:`satqnet_core.scene.build_scene` layers (what RViz/Foxglove show of ``markers``).

Matplotlib 3D, orthographic, the same colours and layers as the markers; for
the README and for a look without a ROS display. ``python -m
satqnet_core.scene_plot --out markers.png [--epoch K] [--pair A B]`` draws an
epoch of the baseline.
"""

import argparse
import sys

import numpy as np

from .earth import R_EARTH_M

__all__ = ["plot_scene"]

_DRAW = {"satellites": 3, "stations": 1.0, "cities": 9, "lcc": 30, "city_component": 50}
_RINGS = ("lcc", "city_component")  # highlights drawn as rings around the stations


def plot_scene(layers, path, elev_deg=40.0, azim_deg=5.0, title=None):
    """Write a PNG of the layers, seen from (elev_deg, azim_deg); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 9), dpi=110, facecolor="#10141c")
    ax = fig.add_subplot(projection="3d", proj_type="ortho", facecolor="#10141c")
    view = np.array([np.cos(np.radians(elev_deg)) * np.cos(np.radians(azim_deg)),
                     np.cos(np.radians(elev_deg)) * np.sin(np.radians(azim_deg)), np.sin(np.radians(elev_deg))])

    def front(p):  # the visible hemisphere: matplotlib does not hide what the Earth covers
        return p @ view > -0.05 * R_EARTH_M

    u, v = np.mgrid[0:2 * np.pi:60j, 0:np.pi:30j]
    for layer in layers:
        pts = layer.points_m
        if layer.kind == "sphere":
            r = layer.scale_m / 2
            ax.plot_surface(r * np.cos(u) * np.sin(v), r * np.sin(u) * np.sin(v), r * np.cos(v),
                            color=tuple(layer.colors[0]), shade=True, linewidth=0)
        elif layer.kind == "sphere_list" and len(pts):
            keep = front(pts)
            if layer.name in _RINGS:
                ax.scatter(pts[keep, 0], pts[keep, 1], pts[keep, 2], facecolors="none",
                           edgecolors=layer.colors[keep][:, :3], linewidths=0.6, s=_DRAW[layer.name],
                           depthshade=False)
            else:
                ax.scatter(pts[keep, 0], pts[keep, 1], pts[keep, 2], c=layer.colors[keep],
                           s=_DRAW.get(layer.name, 4), depthshade=False)
        elif layer.kind == "line_list" and len(pts):
            a, b = pts[0::2], pts[1::2]
            keep = front(a) & front(b)
            for p, q, c in zip(a[keep], b[keep], layer.colors[0::2][keep]):
                ax.plot(*zip(p, q), color=c, lw=1.1)
        elif layer.kind == "line_strip" and len(pts) > 1:
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=tuple(layer.colors[0]), lw=3.0)
    lim = 0.62 * R_EARTH_M  # zoomed on the visible face
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev_deg, azim=azim_deg)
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
