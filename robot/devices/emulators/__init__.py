"""Emulated hardware on pseudo-terminals: the X3 board and the RPLIDAR S2 speak their real protocols,
so the real drivers (robot/devices/drivers) run unchanged against the simulator (see `harness`)."""
