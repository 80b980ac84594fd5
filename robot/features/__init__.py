"""Survey features built on the core session: the autopilot and its planner, grid mode,
calibration, the scan-aware speed governor, supervision, and site localization."""
