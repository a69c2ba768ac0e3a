# satqnet baseline: the paper's operating point (MODEL.md section 11).
# Augmented dual shell 53/98 deg, 10 % polar planes, 550 km, 120 planes x 21
# satellites, anisotropic lattice alpha = 0.8 (d_eq 400 km, land snap 100 km),
# hub-spoke-ring MPC with T = 7 terminals, z_max = 57 deg, 4 h at 1 s.
time:
  start_utc: "2026-01-01T00:00:00Z"
  step_s: 1
  horizon_s: 14400
constellation:
  altitude_km: 550
  planes: 120
  sats_per_plane: 21
  polar_fraction: 0.1
  primary_inclination_deg: 53
  polar_inclination_deg: 98
  raan_span_deg: 360
  phasing: 0
  j2_secular: false
ground:
  alpha: 0.8
  d_eq_km: 400
  row_spacing_deg: 3.6
  min_spacing_km: 50
  land: snap
  snap_radius_km: 100
  regions: null
traffic:
  cities: config/traffic_matrix.csv
link:
  aperture_radius_m: 0.5
  beam_waist_m: 0.10
  wavelength_nm: 810
  zenith_transmission: 0.8
  source_rate_hz: 1.0e+8
  min_rate_hz: 1.0
  max_zenith_deg: 57
service:
  policy: mpc
  terminals: 7
  neighborhood: satellite_nearest
analysis:
  thresholds: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  windows_s: [1, 10, 60, 3600, 14400]
  criteria: [city, lcc]
  tau_method: ips
  phase_bins: 12
