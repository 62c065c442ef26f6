"""The pure planning core: maps, risk, safe A*, key points, the local planner, the hybrid planner."""
