# A patrol of the lab: visits the far corner and comes back, forever (Ctrl-C or SIGTERM stops).
map: ../maps/lab.yaml
initial_pose: [0.6, 0.6, 0.0]
waypoints:
  - [7.2, 9.2]
  - [0.6, 0.6, 0.0]
loop: true
