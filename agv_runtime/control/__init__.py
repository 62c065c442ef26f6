"""Pure control logic: kinematics, odometry, safety rules."""
