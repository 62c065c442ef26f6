"""Pose estimation: wheel odometry and map-based localization behind one interface."""
