"""The package version, on the ground floor so that every layer can stamp its files."""

__version__ = "0.1.0"
