# Per-epoch metrics of G_k (topic `metrics`, one message per epoch k).
# Replaces the one-row PointCloud2 table; the names match its fields
# (S -> mean_rate_hz, E -> total_rate_hz).

# Constants of up_criterion (the same codes as WaitStatus).
uint8 CRITERION_CITY = 0  # CityFrac >= threshold
uint8 CRITERION_LCC = 1   # LCCFrac >= threshold

std_msgs/Header header    # stamp: the epoch's sim time, t_start + k*dt (UTC); frame_id: earth
uint32 k                  # epoch index, 0-based
float64 lcc_frac          # largest connected component / number of stations, in [0, 1]
float64 city_frac         # connected city pairs / all city pairs, in [0, 1]
float64 mean_rate_hz      # S_k: mean edge weight over E_k, ebit/s (0 when E_k is empty)
float64 total_rate_hz     # E_k: sum of edge weights, ebit/s
uint32 n_edges            # |E_k|, station-station edges
uint32 city_pairs         # connected city pairs (numerator of city_frac)
uint32 lcc_size           # stations in the largest connected component
bool held                 # true: epoch missing upstream, the previous epoch's edges were held

# U_k at W = dt, one entry per configured (criterion, threshold); parallel arrays
# of equal length, criteria-major (all thresholds of city, then of lcc).
uint8[] up_criterion      # CRITERION_CITY or CRITERION_LCC
float64[] up_threshold    # theta in (0, 1]
bool[] up                 # 1{fraction >= theta}
