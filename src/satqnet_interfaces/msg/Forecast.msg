# Exact forward waits from epoch k at W = dt (topic `waits/forecast`), computed
# by the controller running the core engine ahead of sim time.
# One entry per configured (criterion, threshold); parallel arrays of equal length.

uint8 CRITERION_CITY = 0
uint8 CRITERION_LCC = 1

std_msgs/Header header    # stamp: sim time of epoch k
uint32 k                  # epoch the waits are measured from
float64 lookahead_s       # how far ahead was computed, s (clipped at the trace end)
uint8[] criterion         # CRITERION_CITY or CRITERION_LCC
float64[] threshold       # theta in (0, 1]
float64[] wait_s          # forward wait W_k, s; inf: not met before the trace end; NaN: not met within lookahead_s
bool[] censored           # true: no finite wait is known (wait_s is inf or NaN)
