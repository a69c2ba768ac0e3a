"""From a resolved config to the objects of one simulation (STYLE.md pipeline).

A :class:`Scenario` holds the constellation, the ground stations, the cities
and their stations, the link model and the service policy, all built once
from a config dict; the batch engine and every ROS node build theirs with
:meth:`Scenario.from_config`, so both front-ends share one schema.
"""

from dataclasses import dataclass

import numpy as np

from . import config as config_mod
from .constellation import Constellation, Shell
from .earth import gmst_rad, parse_utc
from .ground import build_stations
from .link import LinkModel
from .traffic import load_cities, map_cities_to_stations

__all__ = ["Scenario", "build_constellation", "build_ground"]


def build_constellation(cfg):
    """Constellation of a resolved config (ADS shorthand or explicit shells)."""
    c = cfg["constellation"]
    if c.get("shells"):
        shells = [Shell(**s) for s in c["shells"]]
        return Constellation.from_shells(shells, j2_secular=c["j2_secular"])
    return Constellation.from_ads(
        altitude_km=c["altitude_km"], planes=c["planes"], sats_per_plane=c["sats_per_plane"],
        polar_fraction=c["polar_fraction"], primary_inclination_deg=c["primary_inclination_deg"],
        polar_inclination_deg=c["polar_inclination_deg"], raan_span_deg=c["raan_span_deg"],
        phasing=c["phasing"], j2_secular=c["j2_secular"])


def build_ground(cfg):
    """Ground-station lattice of a resolved config (MODEL.md section 3)."""
    g = cfg["ground"]
    return build_stations(alpha=g["alpha"], d_eq_km=g["d_eq_km"], row_spacing_deg=g["row_spacing_deg"],
                          min_spacing_km=g["min_spacing_km"], land=g["land"],
                          snap_radius_km=g["snap_radius_km"], regions=g["regions"])


@dataclass
class Scenario:
    """Everything one trace needs, derived from a resolved config."""

    cfg: dict
    constellation: Constellation
    stations: object
    cities: object
    city_station: np.ndarray
    link: LinkModel
    gmst0_rad: float
    step_s: float
    n_epochs: int
    windows_n: list
    thresholds: list
    policy: str
    terminals: int
    hub_nearest: bool

    @classmethod
    def from_config(cls, cfg):
        """Build the scenario of a resolved config (see ``config.load_config``)."""
        constellation = build_constellation(cfg)
        stations = build_ground(cfg)
        cities = load_cities(cfg["traffic"]["cities_path"])
        city_station = map_cities_to_stations(cities, stations)
        link = LinkModel.from_config(cfg["link"])
        start = parse_utc(cfg["time"]["start_utc"])
        return cls(
            cfg=cfg,
            constellation=constellation,
            stations=stations,
            cities=cities,
            city_station=np.asarray(city_station, dtype=np.int64),
            link=link,
            gmst0_rad=float(gmst_rad(start)),
            step_s=float(cfg["time"]["step_s"]),
            n_epochs=config_mod.n_epochs(cfg),
            windows_n=config_mod.window_epochs(cfg),
            thresholds=list(cfg["analysis"]["thresholds"]),
            policy=cfg["service"]["policy"],
            terminals=int(cfg["service"]["terminals"]),
            hub_nearest=cfg["service"]["neighborhood"] == "hub_nearest",
        )

    @property
    def n_stations(self):
        return int(self.stations.ecef_m.shape[0])

    @property
    def n_satellites(self):
        return int(self.constellation.n_satellites)

    @property
    def n_cities(self):
        return int(len(self.city_station))

    @property
    def station_cities(self):
        """Number of cities mapped to each station."""
        return np.bincount(self.city_station, minlength=self.n_stations).astype(np.int64)

    def times_rel_s(self, k0, k1):
        """Seconds since t_start of epochs k0..k1-1."""
        return np.arange(k0, k1, dtype=np.float64) * self.step_s

    def satellite_ecef_m(self, k0, k1):
        """Satellite ECEF positions for epochs k0..k1-1, shape (k1-k0, n_sat, 3)."""
        return self.constellation.positions_ecef_m(self.times_rel_s(k0, k1), self.gmst0_rad)

    def counts(self):
        """The scenario's counts that ``results.summarize`` reports.

        ``n_satellites``, ``n_stations``, ``n_cities`` and ``period_s`` (the
        primary-shell orbital period, s, for the phase bins).
        """
        return {"n_satellites": self.n_satellites, "n_stations": self.n_stations, "n_cities": self.n_cities,
                "period_s": self.constellation.primary_period_s}
