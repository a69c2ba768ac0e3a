# Waiting-time state of one (criterion, threshold, window) series at epoch k
# (one entry of Waits). Times in seconds of sim time; NaN where no value yet.

uint8 CRITERION_CITY = 0  # CityFrac of the window union graph >= threshold
uint8 CRITERION_LCC = 1   # LCCFrac of the window union graph >= threshold

uint8 criterion           # CRITERION_CITY or CRITERION_LCC
float64 threshold         # theta in (0, 1]
float64 window_s          # memory window W, s (a multiple of dt; W = dt: instantaneous)
uint32 k                  # start epoch of the latest final window (W > dt lags sim time by W/dt - 1 epochs)
bool up                   # U_k
float64 open_down_s       # length of the down run in progress, s (0 when up)
float64 last_down_s       # length of the last closed down run, s (NaN: none closed yet)
float64 mean_wait_s       # mean forward wait over epochs 0..k with a known wait, s (NaN: none)
uint32 n_down_runs        # closed down runs so far
float64 up_fraction       # fraction of epochs 0..k with U = 1, in [0, 1]
