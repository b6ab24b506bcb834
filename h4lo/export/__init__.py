"""Exchange formats out of h4lo: UJIIndoorLoc CSV, IPIN logfile, FIND3 learning data, Anyplace
radio map and GeoJSON (IMDF-like levels, units and states)."""
