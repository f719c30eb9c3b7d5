# The paper's experimental site (8 m x 10 m, three 0.3 m x 1 m blocks, a wall forcing a detour
# through the gap at the west side), static: the canonical task of the lab map.
map: ../maps/lab.yaml
start: [1.0, 1.0, 0.0]
goal: [7.0, 9.0]
time_limit_s: 120
seed: 7
