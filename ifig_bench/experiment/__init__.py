"""Experiments: presets (a budget per method), one run and its directory, the sweep grid,
transfer between engines, and the pictures a run draws."""
