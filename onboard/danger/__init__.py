"""Danger mode: guidance references, the mode logic in 2-D and 3-D."""
