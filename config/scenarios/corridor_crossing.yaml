# A 6 m corridor with 1.4 m free width; a person walks the other way through it, a little off
# the centre line, while the robot is inside. The two just fit side by side.
map: ../maps/corridor.yaml
start: [1.0, 2.0, 0.0]
goal: [11.0, 2.0]
time_limit_s: 90
seed: 5
obstacles:
  - shape: circle
    radius_m: 0.22
    path: [[11.0, 2.25], [1.2, 2.25]]
    speed_mps: 0.6
    mode: once
    start_delay_s: 2.0
