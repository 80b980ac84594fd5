"""Real-hardware drivers: X3 board, RPLIDAR S2, iw/nmcli, gamepad."""
