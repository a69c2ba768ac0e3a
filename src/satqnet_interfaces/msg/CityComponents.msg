# Connected-component label of every city's station (topic `cities/components`,
# one message per epoch). Cities i and j are connected in G_k iff
# labels[i] == labels[j]. Labels are arbitrary small integers, stable within one
# message only.
std_msgs/Header header    # stamp: sim time of epoch k
uint32 k                  # epoch
uint32[] labels           # n_cities labels in G_k (W = dt), indexed by city id

# Optional: the same per memory window W (window union graph G~_{k,W}),
# row-major: window_labels[w * n_cities + i] is city i's label for window_s[w].
# Empty when not published.
float64[] window_s        # windows W, s
uint32[] window_labels    # len(window_s) * n_cities labels
