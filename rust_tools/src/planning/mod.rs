//! Safe reachable region, semantic SLIC waypoints and Fast Marching planning (paper §Waypoint).
