"""Importers of vendors' glider and autopilot logs into gins streams."""
