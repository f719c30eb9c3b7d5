# A short static run in the lab map for hardware in the loop (robotnav sim lab_hil --hil): about
# 4 m across the open floor of the lab_static room, ~12 s of real time.
map: ../maps/lab.yaml
start: [1.0, 1.0, 0.0]
goal: [4.0, 3.0]
time_limit_s: 45
seed: 7
