"""Render the PNG screenshots of docs/tui.md from the real app on the simulated robot.

    /work/venv/bin/python docs/screenshots/make_screenshots.py

Needs `rsvg-convert` (apt-get install librsvg2-bin). The app runs headless on simulated time:
the autopilot surveys for four minutes (in half-second steps the UI follows), then each view is
saved as SVG (Textual's own screenshot) and converted to PNG. rsvg drops leading no-break
spaces of SVG text runs, so they are turned into plain spaces with xml:space="preserve" first.
"""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from robot.config import Config, replace_section  # noqa: E402
from robot.core.clock import SimClock  # noqa: E402
from robot.runner import run_fast  # noqa: E402
from tui.app import AppOptions, build_backend, make_app  # noqa: E402


def to_png(svg: str, png: Path, width: int) -> None:
    svg = svg.replace("&#160;", " ").replace("<svg ", '<svg xml:space="preserve" ', 1)
    with tempfile.NamedTemporaryFile("w", suffix=".svg", delete=False) as fh:
        fh.write(svg)
    subprocess.run(["rsvg-convert", "-w", str(width), fh.name, "-o", str(png)], check=True)
    Path(fh.name).unlink()


async def shoot(size: tuple[int, int], bag_dir: Path, shots: list[tuple[str, list[str]]]) -> None:
    config = replace_section(Config(), "survey", bag_dir=str(bag_dir))
    config = replace_section(config, "teleop", source="keyboard")
    backend = build_backend(config, clock=SimClock(start_ns=time.time_ns()))  # as `drive` does
    app = make_app(backend=backend, options=AppOptions(start_runner=False, clock_text=False,
                                                       color_depth="truecolor", train_epochs=60))
    async with app.run_test(size=size) as pilot:
        await pilot.press("r", "a")
        for _ in range(480):  # 4 minutes in half-second steps, so the UI sees every scan and the trail
            run_fast(backend.sim, backend.session, 0.5)
            await pilot.pause()
        await pilot.press("k")  # hand back to the keyboard
        run_fast(backend.sim, backend.session, 0.5)
        await pilot.pause(0.5)
        for name, keys in shots:
            for key in keys:
                if key == "WAIT":
                    await app.workers.wait_for_complete()
                    await pilot.pause(0.5)
                elif key.startswith("ADVANCE"):
                    run_fast(backend.sim, backend.session, float(key.split(":")[1]))
                    await pilot.pause(0.3)
                else:
                    await pilot.press(key)
                    await pilot.pause(0.3)
            await pilot.pause(0.4)
            to_png(app.export_screenshot(), HERE / f"{name}.png", 10 * size[0] + 200)
            print("wrote", HERE / f"{name}.png")
        await pilot.press("ctrl+q", "y")


def main() -> int:
    if shutil.which("rsvg-convert") is None:
        print("needs rsvg-convert (apt-get install librsvg2-bin)", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        asyncio.run(shoot((120, 40), Path(tmp) / "a", [
            ("survey-coverage-120x40", []),
            ("survey-heatmap-120x40", ["v", "right_square_bracket"]),
            ("survey-samples-120x40", ["v"]),
            ("export-results-120x40", ["v", "e", "WAIT"]),
            ("train-results-120x40", ["escape", "t", "WAIT"]),
            ("help-120x40", ["escape", "question_mark"]),
        ]))
        asyncio.run(shoot((80, 24), Path(tmp) / "b", [
            ("survey-coverage-80x24", []),
            ("estop-80x24", ["space"]),
            ("grid-mode-80x24", ["ctrl+r", "g", "enter"]),
            ("grid-progress-80x24", ["enter", "ADVANCE:2.2"]),
            ("floor-80x24", ["ADVANCE:3", "g", "f", "up", "up", "tab", "L", "i", "b"]),
        ]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
