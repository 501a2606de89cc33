"""Embedded conveyor presets (TOML files read with importlib.resources)."""
