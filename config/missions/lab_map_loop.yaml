# A mapping drive of the lab (robotnav map / robotnav bench mapping): one loop around the lower
# room's pillar, back to the start. The map is the world it was written for (unused by the mapper).
map: ../maps/lab.yaml
initial_pose: [1.0, 1.0, 0.0]
waypoints:
  - [6.8, 1.0]
  - [6.8, 4.8]
  - [1.2, 4.8]
  - [1.0, 1.0, 0.0]
