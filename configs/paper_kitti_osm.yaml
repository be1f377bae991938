# Interval paper §VII, Table III: "Evaluation of KITTI 0027 with OSM data".
#   map uncertainty   ± 2.5 m horizontal position, ± 6.0° facade orientation (the paper found larger
#                     inconsistencies between KITTI and OSM than in Hanover)
#   initial pose      ± 5 m, ± 10°
#   MCL baseline      400 particles, uniform in the first prior box × yaw interval, weighted mean
# `hybridloc reproduce` simulates an HDL-64 drive with the `kitti-osm` map-error model inside these bounds
# (docs/reproduce.md): our data has no OSM extract of the KITTI 0027 area.
extends: paper_lod2.yaml
map:
  pos_bound_m: 2.5
  angle_bound_deg: 6.0
