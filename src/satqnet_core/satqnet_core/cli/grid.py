"""``satqnet grid``: the ground-station lattice as CSV."""

import csv

from .args import add_config_args, config_from_args, out_file, preflight

__all__ = ["register", "cmd_grid"]


def cmd_grid(args):
    """Write the ground-station lattice as CSV."""
    from ..scenario import build_ground

    cfg = config_from_args(args)
    preflight(cfg, args, "grid", scope="ground")
    out = out_file(args.out)
    stations = build_ground(cfg)
    rec = stations.to_records()
    cols = ["id", "lat_deg", "lon_deg", "row", "snapped", "x_m", "y_m", "z_m"]
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(len(rec["id"])):
            row = []
            for c in cols:
                v = rec[c][i]
                if c in ("lat_deg", "lon_deg"):
                    row.append(f"{float(v):.6f}")
                elif c in ("x_m", "y_m", "z_m"):
                    row.append(f"{float(v):.3f}")
                elif c == "snapped":
                    row.append(int(bool(v)))
                else:
                    row.append(int(v))
            w.writerow(row)
    g = cfg["ground"]
    print(f"{len(rec['id'])} stations (alpha {g['alpha']:g}, d_eq {g['d_eq_km']:g} km, land {g['land']}) -> {out}")
    return 0


def register(sub):
    """Add the ``grid`` verb."""
    p = sub.add_parser("grid", help="write the ground-station lattice as CSV")
    add_config_args(p)
    p.add_argument("--out", default="stations.csv", help="output CSV (default stations.csv)")
    p.set_defaults(func=cmd_grid)
