# One city of the traffic model (one entry of Cities).
uint32 id                 # city id: index into the city table (and into CityComponents.labels)
string name               # as in the cities CSV, e.g. "London"
string country            # ISO 3166-1 alpha-2 code, e.g. "GB"
float64 lat_deg           # latitude as in the cities CSV, degrees north, [-90, 90]
float64 lon_deg           # longitude, degrees east, [-180, 180]
uint32 station            # id of the ground station serving the city (ground_stations.id)
