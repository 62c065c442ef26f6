"""Fleet interfaces of the shell: protocols through which a master control sends the robot work."""
