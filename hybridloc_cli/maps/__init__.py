"""Building maps: OSM and CityGML readers, projection to UTM, facades, occupancy grids.

:func:`load_map` is the entry point: it detects the format from the file's contents (gzip / bz2 magic, OSM
PBF header, XML root ``osm`` / ``CityModel``), reads it with the reader registered in
:data:`~.loader.READERS` (:mod:`.osm`, :mod:`.citygml`), projects everything to the UTM zone of the map's
centre and builds the facades (:mod:`.facades`). See ``docs/maps.md``.
"""

from .facades import build_facades
from .loader import READERS, detect_format, load_map, map_summary

__all__ = ["READERS", "build_facades", "detect_format", "load_map", "map_summary"]
