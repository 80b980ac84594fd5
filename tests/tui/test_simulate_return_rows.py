"""`simulate` prints the autopilot's battery-aware return and the supervisor's stops."""

from __future__ import annotations

from tui.commands.simulate import _return_and_stops


def test_simulate_prints_the_return_and_the_stops() -> None:
    events = ("info:teleop:driving with: autopilot",
              "info:teleop:autopilot: battery: returning to the start "
              "(1.4 m, 10.8 V now, within the reserve)",
              "info:teleop:autopilot: frontier at (8.0, 3.4) dropped: no path",
              "info:teleop:autopilot: home: stopped, battery 10.57 V, 0.04 m from the start",
              "warning:safety:autopilot stopped: low battery: 10.48 V < 10.5 V; press y to resume")
    assert _return_and_stops(events) == [
        "battery: returning to the start (1.4 m, 10.8 V now, within the reserve)",
        "home: stopped, battery 10.57 V, 0.04 m from the start",
        "autopilot stopped: low battery: 10.48 V < 10.5 V; press y to resume"]
