"""Mapping from the robot's own sensors: a log-odds occupancy grid built from lidar scans,
scan-to-map matching against the map being built, keyframes, loop closure over a pose graph, and
export to a map_server map (:mod:`robotnav.maps.io`).

Handed data (scans in the base frame, odometry poses), never devices: the application drives it.
"""

from robotnav.mapping.params import MappingParams
from robotnav.mapping.slam import Mapper, MapperStats

__all__ = ["MappingParams", "Mapper", "MapperStats"]
