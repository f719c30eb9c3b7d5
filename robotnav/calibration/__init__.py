"""Calibration: the estimation behind ``robotnav calibrate imu|odometry|lidar`` (pure numpy, no
devices, no simulator) and the calibration file's schema (:mod:`robotnav.calibration.schema`)."""
