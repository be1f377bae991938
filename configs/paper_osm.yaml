# Interval paper §VII, Table II: "Evaluation of T_1 with OSM data".
#   map uncertainty   ± 1.8 m horizontal position, ± 4.5° facade orientation (OpenStreetMap, Hanover)
#   initial pose      ± 5 m, ± 10°
#   MCL baseline      400 particles, uniform in the first prior box × yaw interval, weighted mean
# `hybridloc reproduce` simulates the drive with the `osm` map-error model inside these bounds (docs/reproduce.md).
extends: paper_lod2.yaml
map:
  pos_bound_m: 1.8
  angle_bound_deg: 4.5
