"""Occupancy grids, ROS map_server I/O, inflation and clearance fields."""
