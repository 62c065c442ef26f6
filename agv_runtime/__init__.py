"""agv-runtime: onboard software of an autonomous mobile robot (hybrid safe A* + adaptive window)."""

__version__ = "0.1.0"
