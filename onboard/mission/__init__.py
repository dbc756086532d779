"""The mission stored on board: the scenario schema (fleet, formation, limits, obstacles) and its loader."""
