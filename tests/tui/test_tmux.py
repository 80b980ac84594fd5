"""A real terminal: `wifi-survey drive` in tmux, driven by send-keys, checked by capture-pane and files.

Real time, the real control-loop thread, the simulated robot: record while driving, export, train,
quit. Skipped (with the reason) where tmux is not installed; CI installs it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest

from pipeline.fingerprints import read_csv

pytestmark = [
    pytest.mark.tmux,
    pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)"),
]

WIFI_SURVEY = Path(sys.executable).with_name("wifi-survey")


class Tmux:
    def __init__(self, name: str, env: dict[str, str]) -> None:
        self.name = name
        self.env = env

    def run(self, *args: str) -> str:
        done = subprocess.run(["tmux", *args], check=True, capture_output=True, text=True, env=self.env)
        return done.stdout

    def keys(self, *keys: str) -> None:
        self.run("send-keys", "-t", self.name, *keys)

    def screen(self) -> str:
        return self.run("capture-pane", "-p", "-t", self.name)

    def wait_for(self, ok: Callable[[str], bool], timeout: float, what: str) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            text = self.screen()
            if ok(text):
                return text
            time.sleep(0.25)
        raise AssertionError(f"timed out waiting for {what}; screen:\n{self.screen()}")


def scans_on_screen(text: str) -> int:
    m = re.search(r"scans\s+(\d+)\s+·", text)
    return int(m.group(1)) if m else -1


@pytest.fixture
def tmux(tmp_path: Path):
    env = {**os.environ, "HOME": str(tmp_path), "XDG_CONFIG_HOME": str(tmp_path / "config"),
           "XDG_CACHE_HOME": str(tmp_path / "cache"), "TERM": "xterm-256color",
           "TMUX_TMPDIR": str(tmp_path)}
    env.pop("TMUX", None)
    t = Tmux(f"ws-{uuid.uuid4().hex[:8]}", env)
    yield t
    subprocess.run(["tmux", "kill-session", "-t", t.name], capture_output=True, env=env)
    subprocess.run(["tmux", "kill-server"], capture_output=True, env=env)


def test_drive_record_export_train_quit_in_tmux(tmux: Tmux, tmp_path: Path) -> None:
    # `wifi-survey` with no verb: the TUI, configured only by the user's config file
    bags = tmp_path / "bags"
    config = tmp_path / "config" / "wifi-survey" / "config.toml"
    config.parent.mkdir(parents=True)
    config.write_text(f'[teleop]\nsource = "keyboard"\n[sim]\nseed = 2\n[survey]\nbag_dir = "{bags}"\n')
    rc_file = tmp_path / "rc"
    cmd = f"{WIFI_SURVEY}; echo $? > {rc_file}; sleep 30"
    tmux.run("new-session", "-d", "-s", tmux.name, "-x", "120", "-y", "40", cmd)
    screen = tmux.wait_for(lambda s: "status" in s and "scans" in s, 60, "the survey screen")
    # What is driven and which config was read, on the first line (HOME is tmp_path here).
    assert screen.splitlines()[0].startswith(" SIMULATOR  config ~/config/wifi-survey/config.toml · ")

    tmux.keys("r")
    tmux.wait_for(lambda s: "REC" in s, 10, "recording to start")
    tmux.keys("q")  # gear up
    for n in range(40):  # ~8 s of driving by key auto-repeat, turning now and then
        tmux.keys("j" if n % 10 == 9 else "i")
        time.sleep(0.2)
    screen = tmux.wait_for(lambda s: scans_on_screen(s) >= 6, 20, "6 scans")
    assert "gear 2/3" in screen
    [bag] = list(bags.iterdir())
    today = datetime.now(timezone.utc)
    assert bag.name.startswith(f"survey-{today:%Y%m%d}-"), bag.name  # named when it was made

    tmux.keys("e")  # stops the recording, exports
    tmux.wait_for(lambda s: "export finished" in s, 60, "the export results")
    csv = bag.parent / f"{bag.name}-dataset" / f"{bag.name}.csv"
    table = read_csv(csv)
    assert len(table) >= 6 and len(table.bssids) >= 10

    tmux.keys("Escape")
    time.sleep(0.5)
    tmux.keys("t")
    screen = tmux.wait_for(lambda s: "train finished" in s, 120, "the training results")
    assert "RMSE" in screen
    from pipeline.modeldir import load

    # the saved model loads and locates the survey (auto may choose a KNN/GP: no model.pt then)
    xy, _ = load(csv.parent / "model").predict_table(table)
    assert xy.shape == (len(table), 2) and np.isfinite(xy).all()

    tmux.keys("Escape")
    time.sleep(0.5)
    tmux.keys("C-q")  # not recording any more: quits without asking
    end = time.monotonic() + 30
    while not rc_file.exists() and time.monotonic() < end:
        time.sleep(0.2)
    assert rc_file.read_text().strip() == "0"
    assert (bag / "metadata.yaml").exists()
    after = tmux.screen()
    assert f"csv: {csv}" in after.replace("\n", "")


def test_ssh_drop_closes_the_bag_and_stops(tmux: Tmux, tmp_path: Path) -> None:
    """Killing the terminal (SIGHUP, as when SSH drops) while recording and driving."""
    from rosbags.rosbag2 import Reader

    from pipeline.schema import typestore

    bags = tmp_path / "bags"
    cmd = f"{WIFI_SURVEY} drive --sim --keyboard-only --bag-dir {bags}"
    tmux.run("new-session", "-d", "-s", tmux.name, "-x", "100", "-y", "30", cmd)
    tmux.wait_for(lambda s: "status" in s and "scans" in s, 60, "the survey screen")
    tmux.keys("r")
    tmux.wait_for(lambda s: "REC" in s, 10, "recording to start")
    for _ in range(10):
        tmux.keys("i")
        time.sleep(0.2)
    tmux.run("kill-session", "-t", tmux.name)  # SIGHUP to the app, mid-drive
    [bag] = list(bags.iterdir())
    end = time.monotonic() + 20
    while not (bag / "metadata.yaml").exists() and time.monotonic() < end:
        time.sleep(0.2)
    store = typestore()
    with Reader(bag) as reader:
        msgs = [(c.topic, store.deserialize_cdr(raw, c.msgtype)) for c, _t, raw in reader.messages()]
    cmds = [m for topic, m in msgs if topic == "/cmd_vel"]
    assert max(c.linear.x for c in cmds) > 0  # it was driving
    assert (cmds[-1].linear.x, cmds[-1].linear.y, cmds[-1].angular.z) == (0, 0, 0)
    assert [m.kind for topic, m in msgs if topic == "/survey/event"][-1] == "stop"
