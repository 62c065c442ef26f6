"""Zenoh telemetry: state publishing, remote commands, liveliness."""
