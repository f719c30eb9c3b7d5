# The same robot as config/robot.yaml, with every driver backend simulated.
drive: mecanum

map:
  file: lab   # the map `robotnav serve` loads without --map

geometry:
  wheel_radius_m: 0.0485
  lx_m: 0.095
  ly_m: 0.105
  footprint_radius_m: 0.18
  encoder_counts_per_rev: 1320

limits:
  max_vx_mps: 0.5
  max_vy_mps: 0.4
  max_wz_radps: 1.5
  max_ax_mps2: 1.0
  max_ay_mps2: 1.0
  max_alpha_radps2: 3.0
  max_wheel_speed_radps: 30.0
  min_vx_mps: -0.2

drivers:
  lidar:
    backend: sim
  imu:
    backend: sim
  motors:
    backend: sim

loop:
  rate_hz: 20.0

dwa:
  yaw_mode: hold                # issue 15: turning the base to face each local goal bent the driven
                                # path into arcs (a rolled-out body twist with a turn is an arc): holding
                                # the heading, the robot strafes along the key-point lines instead
                                # (lab_static 4.0 -> 3.1 turning points). face_goal drives forward, the
                                # faster axis (0.5 vs 0.4 m/s); 0 collisions either way over 10 seeds.
  beta_stob: 0.3                # issue 15: the paper's 0.7 and a 0.3 m cap pulled the robot off the
  stob_cap_m: 0.05              # key-point lines at every corner (turning points); the collision test
                                # and eq. 12 keep it safe. The direction-change term (epsilon_smooth)
                                # stays off: at 0.3 it drove lab_dynamic seed 13 into a walker's turn.

sim:                          # the simulated world's physics (robotnav sim only)
  physics_rate_hz: 100.0
  motor_time_constant_s: 0.05
  max_wheel_accel_radps2: 60.0
  wheel_slip_std: 0.02
  # truth:                      # how the simulated robot really is, where it differs from what the
  #   wheel_radius_m: 0.0500    # stack believes (the sections above); see README, Calibration
  #   lidar_mount_yaw_rad: 0.035
