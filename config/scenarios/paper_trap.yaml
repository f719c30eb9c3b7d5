# The paper's grid task (Figs. 11, 12, 15): start (1, 0), goal (10, 10). A U-shaped pocket open
# towards the start sits across the straight line to the goal: DWA alone drives into it.
map: ../maps/paper_grid.yaml
start: [1.0, 0.0, 1.5707963]
goal: [10.0, 10.0]
time_limit_s: 180
seed: 11
