# lab_static with a box put down after mapping, across the planned route at the west end of the
# detour wall: the robot must see it with the lidar and replan through the rest of the gap.
map: ../maps/lab.yaml
start: [1.0, 1.0, 0.0]
goal: [7.0, 9.0]
time_limit_s: 150
seed: 7
static_additions:
  - {shape: box, center: [2.15, 6.0], size_m: [0.9, 0.6]}
