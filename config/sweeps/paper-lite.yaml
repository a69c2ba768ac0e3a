# paper-lite: a reduced version of the paper's design space that feeds every
# figure of `satqnet report` and finishes on a 2-core machine within an hour
# (docs/results/ holds its committed report; docs/results/REPRODUCE.md the commands).
#
# Differences from config/sweeps/paper.yaml, to fit the budget:
# - horizon 1 h instead of 4 h (windows 1 s .. 1 h); every other key is the
#   baseline (config/baseline.yaml) except the thresholds, which add fine steps
#   0.90, 0.91, ..., 1.00 for the ADS-vs-SS figure;
# - one constellation grid G shared by every block, so every family is swept on
#   the same points (the report's shared-grid rule then drops nothing from the
#   lattice, shell and service comparisons): altitudes 550 and 1200 km, planes
#   {30, 60, 120, 240} x satellites per plane {10, 20, 40, 60} within 5000
#   satellites (13 points per altitude, N_sat 300 .. 4800; S = 40 and 60 close
#   the along-track gaps of S <= 21 at low altitude);
# - alpha {-1, 0, 0.5, 0.8, 1.2}; T 2 (BPC) .. 7 (MPC 3, 4, 5, 6, 7);
#   f_polar {0, 0.05, 0.1, 0.15};
# - the secondary altitudes 500, 700, 900 and 1400 km run on the same grid G at
#   alpha 0.8, MPC T = 7, f_polar 0.1 only: they enter the altitude figures
#   (curves per altitude on G) and, having no counterpart in the other
#   families, never a cross-family envelope (shared-grid rule);
# - the single shell and ADS once more without Stockholm and Helsinki (the
#   cities of station 876 at 61.2 N, never served by a 53 deg shell): the
#   report's fine-threshold ADS-vs-SS figure shows both city lists.
#
# Cost: the engine's work is about proportional to satellites x epochs and
# grows with the footprint (altitude); `satqnet sweep --dry-run` prints the
# configuration count and satellite-epochs. The previous paper-lite
# (2.95e9 satellite-epochs) took 549 s with 2 workers: about 0.37 us per
# satellite-epoch and core. docs/results/REPRODUCE.md has this file's estimate.
name: paper-lite
description: >-
  Reduced paper sweep (1 h horizon, one shared grid: altitudes 550/1200 km,
  planes 30-240 x S 10-60 within 5000 satellites; T 2-7; alpha -1..1.2;
  f_polar 0-0.15; 500-1400 km at the reference point; fine thresholds 0.9-1)
base: baseline.yaml
set:
  time.horizon_s: 3600
  analysis.windows_s: [1, 10, 60, 600, 3600]
  analysis.thresholds: [0.5, 0.6, 0.7, 0.8, 0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99, 1.0]
filters:
  - "n_satellites <= 5000"
blocks:
  # Design question 1: longitudinal, uniform and anisotropic lattices (MPC T = 7, ADS 10 %).
  - name: ground
    axes:
      ground.alpha: [-1, 0, 0.5, 0.8, 1.2]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [10, 20, 40, 60]
  # Design question 2: single shell (f_polar 0) against ADS with 5, 10 (in `ground`) and 15 % polar planes.
  - name: constellation
    axes:
      constellation.polar_fraction: [0, 0.05, 0.15]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [10, 20, 40, 60]
  # The same without the two cities of station 876 (SS and ADS 10 %).
  - name: constellation-no-876
    set:
      traffic.cities: cities-without-stockholm-helsinki.csv
    axes:
      constellation.polar_fraction: [0, 0.1]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [10, 20, 40, 60]
  # Design question 3: BPC (T = 2) and MPC T = 3..6 per lattice family (T = 7 is in `ground`),
  # within the paper's terminal budget N_sat x T <= 15000.
  - name: service
    axes:
      ground.alpha: [-1, 0, 0.8]
      "service.policy, service.terminals": [[bpc, 2], [mpc, 3], [mpc, 4], [mpc, 5], [mpc, 6]]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [10, 20, 40, 60]
    filters:
      - "n_terminals <= 15000"
  # Secondary parameters: altitude on the same grid G (550 and 1200 km are in `ground`).
  - name: secondary
    axes:
      constellation.altitude_km: [500, 550, 700, 900, 1200, 1400]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [10, 20, 40, 60]
