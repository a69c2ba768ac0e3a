# paper-lite: a coarse subset of the paper's design space that feeds every
# figure of `satqnet report` and finishes on a 2-core machine in well under an
# hour (docs/results/ holds its committed report).
#
# Differences from config/sweeps/paper.yaml, to fit the budget:
# - horizon 1 h instead of 4 h (windows 1 s .. 1 h); every other key is the
#   baseline (config/baseline.yaml);
# - altitudes 550 and 1200 km (secondary block: 550, 900, 1200, 1400 km);
# - a constellation ladder of planes {30, 60, 75, 120, 240} x satellites per
#   plane {10, 15, 20} (N_sat 300 .. 4800) instead of the full 30-360 x 9-60 grid;
# - alpha {-1, 0, 0.5, 0.8, 1.2}; T {2 (BPC), 3, 5, 7}; f_polar {0, 0.05, 0.1, 0.15}.
#
# Cost: the engine's work is about proportional to satellites x epochs and
# grows with the footprint (altitude). Measured on the 2-core development
# machine (shared, see the report): 0.3 us per satellite-epoch at 550 km and
# 0.6 us at 1200 km (MPC T = 7, alpha 0.8), BPC and T = 3 about 0.6-0.7 of
# that, alpha = -1 (2055 stations) about 1.45 x. `satqnet sweep --dry-run`
# prints the configuration count and satellite-epochs.
name: paper-lite
description: >-
  Coarse subset of the paper's sweeps (1 h horizon, altitudes 550/1200 km,
  N_sat 300-4800) covering every report figure.
base: baseline.yaml
set:
  time.horizon_s: 3600
  analysis.windows_s: [1, 10, 60, 600, 3600]
blocks:
  # Design question 1: longitudinal, uniform and anisotropic lattices (MPC T = 7, ADS 10 %).
  - name: ground
    axes:
      ground.alpha: [-1, 0, 0.5, 0.8, 1.2]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 75, 120, 240]
      constellation.sats_per_plane: [10, 15, 20]
  # Design question 2: single shell (f_polar 0) against ADS with 5 and 15 % polar planes.
  - name: constellation
    axes:
      constellation.polar_fraction: [0, 0.05, 0.15]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 75, 120, 240]
      constellation.sats_per_plane: [10, 15, 20]
  # Design question 3: BPC (T = 2) and MPC T = 3, 5 per lattice family (T = 7 is in `ground`),
  # within the paper's terminal budget N_sat x T <= 15000.
  - name: service
    axes:
      ground.alpha: [-1, 0, 0.8]
      "service.policy, service.terminals": [[bpc, 2], [mpc, 3], [mpc, 5]]
      constellation.altitude_km: [550, 1200]
      constellation.planes: [30, 60, 75, 120, 240]
      constellation.sats_per_plane: [10, 15, 20]
    filters:
      - "n_terminals <= 15000"
  # Secondary parameters: altitude, planes and satellites per plane (S = 21 as in the paper).
  - name: secondary
    axes:
      constellation.altitude_km: [550, 900, 1200, 1400]
      constellation.planes: [30, 60, 120, 240]
      constellation.sats_per_plane: [9, 15, 21]
