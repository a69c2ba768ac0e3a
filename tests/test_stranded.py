"""Stranded-city diagnostics (README "summary.json": ``cities``, ``stranded``) on hand-made epochs.

Five stations; cities A at 0, B at 1, C and D both at 2, E at 4; station 3
has no city (5 cities, so the majority component needs >= 3 of them).
Expected counts are worked out epoch by epoch in the comments.
"""

import numpy as np

from satqnet_core.engine import Connectivity, EdgeList, StationUse
from satqnet_core.results import city_diagnostics, format_summary_table

CITY_STATION = np.array([0, 1, 2, 2, 4])
NAMES = ["A", "B", "C", "D", "E"]
N_ST = 5
EPOCHS = [
    [(0, 1), (1, 3)],  # {0,1,3} holds A, B: both paired; {2} holds C, D (same station: not paired); E alone
    [(0, 2), (1, 2)],  # {0,1,2} holds A, B, C, D: 4 > 5/2, the majority component; E alone
    [],                # nothing served
    [(3, 4)],          # E's station is served, but its component holds no other city
]


def edges(pairs):
    a = np.array([p[0] for p in pairs], np.int32)
    b = np.array([p[1] for p in pairs], np.int32)
    return EdgeList(a, b, np.zeros(a.size, np.int32), np.ones(a.size))


def hand_connectivity():
    conn = Connectivity(1.0, N_ST, np.bincount(CITY_STATION, minlength=N_ST), [1], [0.5, 1.0], len(EPOCHS),
                        city_station=CITY_STATION, city_names=NAMES)
    for pairs in EPOCHS:
        conn.push(edges(pairs))
    return conn


def test_station_counts_by_hand():
    use = hand_connectivity().station_use
    assert use.n_epochs == 4
    assert use.served.tolist() == [2, 2, 1, 2, 1]     # station 3: epochs 0 and 3
    assert use.paired.tolist() == [2, 2, 1, 0, 0]     # station 2 only in epoch 1; no city at 3
    assert use.majority.tolist() == [1, 1, 1, 0, 0]


def test_city_diagnostics_by_hand():
    trace = hand_connectivity().trace()
    d = city_diagnostics(trace.station_use)
    c = d["cities"]
    assert c["name"] == NAMES and c["station"] == CITY_STATION.tolist()
    assert c["served_fraction"] == [0.5, 0.5, 0.25, 0.25, 0.25]
    assert c["paired_fraction"] == [0.5, 0.5, 0.25, 0.25, 0.0]
    assert c["majority_fraction"] == [0.25, 0.25, 0.25, 0.25, 0.0]
    assert d["stranded"] == {"never_served": [], "never_paired": ["E"], "never_in_majority": ["E"],
                             "stations": [4]}


def test_a_never_served_station_strands_its_cities_and_the_table_names_them():
    use = StationUse(np.bincount(CITY_STATION, minlength=N_ST), CITY_STATION, NAMES)
    for _ in range(3):
        use.push(np.array([0, 1]), np.array([1, 4]))  # {0,1,4}: A, B, E = 3 of 5 cities; C, D never served
    d = city_diagnostics(use)
    assert d["stranded"]["never_served"] == ["C", "D"]
    assert d["stranded"]["never_in_majority"] == ["C", "D"] and d["stranded"]["stations"] == [2]
    assert d["cities"]["majority_fraction"] == [1.0, 1.0, 0.0, 0.0, 1.0]
    summary = {"n_stations": N_ST, "n_satellites": 1, "n_cities": 5, "n_epochs": 3,
               "series": {"S": {"mean": 1.0, "se": 0.1, "tau_int": 0.5, "n_eff": 3.0},
                          "city_frac": {"mean": 0.3}, "lcc_frac": {"mean": 0.6}},
               "waits": [], **d}
    text = format_summary_table(summary, window_s=1.0)
    assert "stranded cities (never in the cities' majority component, W = dt): C, D [stations 2]" in text
    assert "never served: C, D" in text


def test_a_trace_without_counts_has_no_stranded_keys():
    conn = hand_connectivity()
    trace = conn.trace()
    assert trace.station_use is not None and trace.station_use is not conn.station_use  # a copy
    conn.reset()
    assert conn.station_use.n_epochs == 0 and trace.station_use.n_epochs == 4
