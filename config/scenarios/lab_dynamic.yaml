# lab_static with people crossing the route (0.3-1.2 m/s), as in the paper's Fig. 18.
map: ../maps/lab.yaml
start: [1.0, 1.0, 0.0]
goal: [7.0, 9.0]
time_limit_s: 150
seed: 7
obstacles:
  - shape: circle               # crosses the way to the gap, before the wall
    radius_m: 0.25
    path: [[0.45, 4.7], [2.4, 4.7]]
    speed_mps: 0.6
    mode: pingpong
  - shape: circle               # walks north-south just past the gap, fast
    radius_m: 0.25
    path: [[3.2, 6.6], [3.2, 9.5]]
    speed_mps: 1.2
    mode: pingpong
    start_delay_s: 4.0
  - shape: circle               # slow, across the last leg to the goal
    radius_m: 0.2
    path: [[6.0, 9.6], [6.0, 6.6]]
    speed_mps: 0.3
    mode: pingpong
    start_delay_s: 6.0
  - shape: box                  # a trolley pushed along the north side, then back
    size_m: [0.6, 0.4]
    path: [[1.0, 8.0], [3.6, 8.0]]
    speed_mps: 0.5
    mode: pingpong
    start_delay_s: 10.0
