# A 6 m corridor only 1.0 m wide (y = 1.5..2.5 m); a person walks the other way through it,
# keeping to their right-hand wall (0.03 m from it), and steps aside into the hall at the end.
# The two fit past each other with 0.1 m between them only if the robot keeps to its own
# right-hand wall too: it must keep to its side and slow or pull over, not back away.
map: ../maps/corridor_1m.yaml
start: [1.0, 2.0, 0.0]
goal: [11.0, 2.0]
time_limit_s: 90
seed: 11
obstacles:
  - shape: circle
    radius_m: 0.2
    path: [[10.5, 2.27], [2.6, 2.27], [1.6, 3.4]]
    speed_mps: 0.6
    mode: once
    start_delay_s: 2.0
