"""MCAP recording of everything the runtime sees and does."""
