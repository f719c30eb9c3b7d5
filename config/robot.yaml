# The real robot: 4 x 97 mm mecanum wheels, RPLidar A1 on USB serial, MPU9250 on I2C bus 1,
# motor MCU on USB serial. Units are in the key names; angles in rad.
drive: mecanum

map:
  file: lab   # the map `robotnav serve` loads without --map: your map_server YAML (a path relative
              # to this file, or absolute), or a bundled map's name

geometry:
  wheel_radius_m: 0.0485
  lx_m: 0.095                 # half wheelbase (centre to front axle)
  ly_m: 0.105                 # half track (centre to wheel contact, sideways)
  footprint_radius_m: 0.18
  encoder_counts_per_rev: 1320   # 11 PPR x 4 (quadrature) x 30:1 gearbox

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
    backend: rplidar
    port: /dev/rplidar          # config/udev/99-robotnav.rules names it (was /dev/ttyUSB0)
  imu:
    backend: mpu9250
    bus: 1
    address: 0x68
  motors:
    backend: mcu_serial
    port: /dev/robotnav-mcu     # ditto (was /dev/ttyACM0)

# The Pi 3B+ is about 10x slower than the development machine, where a 20 Hz cycle of the full
# stack measures ~1.65 ms p50 / ~2.9-3.4 ms p99 normalised (README, Benchmarks: `robotnav bench
# loop`, 2026-12-22): ~17 / ~29-34 ms on the Pi, about the 40 % headroom at p99 in 50 ms. The p99
# holds with loop.balance_scan_cycles (on by default): without it the scan cycles reach ~37 ms.
# (A smaller DWA window, 7x5x7, saved little and collided once on lab_dynamic in the sim at 10 Hz;
# the default 9x7x9 did not.)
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
