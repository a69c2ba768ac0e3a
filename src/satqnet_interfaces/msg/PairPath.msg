# A path between the stations of two cities in G_k (AwaitConnectivity result).
string city_a             # city name
string city_b             # city name
bool connected            # false: no path in G_k (the arrays below are empty)
uint32[] stations         # station ids from city_a's station to city_b's, hops + 1 entries
uint32[] satellites       # satellite serving each hop, hops entries
float64[] rates_hz        # entanglement rate of each hop, ebit/s, hops entries
float64 bottleneck_hz     # min(rates_hz), ebit/s (0 when not connected)
