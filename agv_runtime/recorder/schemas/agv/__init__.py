"""Data only: JSON Schemas of agv-runtime's own MCAP channels."""
