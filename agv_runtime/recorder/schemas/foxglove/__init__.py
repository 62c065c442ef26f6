"""Data only: Foxglove JSON Schemas from @foxglove/schemas 2.1.0 (see README.md)."""
