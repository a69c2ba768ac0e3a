# paper: the design space of the paper's results section at full scale
# (MODEL.md section 10), for a cluster: `satqnet sweep config/sweeps/paper.yaml
# --dask tcp://SCHEDULER:8786`. Horizon 4 h at 1 s and windows 1 s .. 4 h are
# the baseline's (config/baseline.yaml); so are every key not swept here.
#
# Axes (paper, "Results"): altitude 500-1400 km, planes 30-360, satellites per
# plane 9-60, terminals T 2-7 (BPC T = 2 vs MPC T = 3..7), lattice exponent
# alpha in {-1, 0, 0.5..1.5}, polar fraction 0-0.15. The paper shows budgets
# up to 5000 satellites and 15000 terminals: larger constellations are
# filtered out (BPC keeps up to 7500 satellites, i.e. 15000 terminals).
# `satqnet sweep --dry-run config/sweeps/paper.yaml` prints the counts.
name: paper
description: >-
  The paper's sweeps at full scale: altitude 500-1400 km, planes 30-360,
  S 9-60, T 2-7 (BPC vs MPC), alpha {-1, 0, 0.5..1.5}, f_polar 0-0.15, 4 h.
base: baseline.yaml
blocks:
  # Design question 1 and the secondary parameters: lattice families over the
  # constellation grid, MPC T = 7, ADS with 10 % polar planes.
  - name: ground
    axes:
      ground.alpha: [-1, 0, 0.5, 0.8, 1.0, 1.25, 1.5]
      constellation.altitude_km: {start: 500, stop: 1400, step: 100}
      constellation.planes: [30, 45, 60, 90, 120, 180, 240, 360]
      constellation.sats_per_plane: [9, 12, 15, 18, 21, 25, 30, 40, 50, 60]
    filters:
      - "n_satellites <= 6000"
  # Design question 2: single shell and ADS with 5-15 % polar planes, anisotropic lattices.
  - name: constellation
    axes:
      constellation.polar_fraction: [0, 0.05, 0.15]
      ground.alpha: [0.5, 0.8, 1.0, 1.25, 1.5]
      constellation.altitude_km: {start: 500, stop: 1400, step: 100}
      constellation.planes: [30, 45, 60, 90, 120, 180, 240, 360]
      constellation.sats_per_plane: [9, 12, 15, 18, 21, 25, 30, 40, 50, 60]
    filters:
      - "n_satellites <= 6000"
  # Design question 3: BPC (T = 2) against MPC with T = 3..6 (T = 7 is in `ground`)
  # per lattice family, within a terminal budget of 15000.
  - name: service
    axes:
      ground.alpha: [-1, 0, 0.5, 0.8, 1.0, 1.25, 1.5]
      "service.policy, service.terminals": [[bpc, 2], [mpc, 3], [mpc, 4], [mpc, 5], [mpc, 6]]
      constellation.altitude_km: {start: 500, stop: 1400, step: 100}
      constellation.planes: [30, 45, 60, 90, 120, 180, 240, 360]
      constellation.sats_per_plane: [9, 12, 15, 18, 21, 25, 30, 40, 50, 60]
    filters:
      - "n_terminals <= 15000"
