# The city table (topic `cities`, latched: transient-local durability, reliable).
std_msgs/Header header    # stamp: sim time of t_start
City[] cities             # ordered by id (cities[i].id == i)
