"""Building maps: OSM and CityGML readers, projection to UTM, facades, occupancy grids."""
