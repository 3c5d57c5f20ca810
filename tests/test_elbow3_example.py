"""The elbow3 example's launch file: plant + a 3-muscle limb process (+ the recorder) really run."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "examples" / "elbow3"
CLI = [sys.executable, "-m", "musclenet.nodes.cli"]


def test_launch_file_is_valid() -> None:
    proc = subprocess.run([*CLI, "launch", str(EXAMPLE / "launch.toml"), "--dry-run"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "elbow3.driver:Elbow3Driver" in proc.stdout


def test_plant_limb_and_recorder_handle_three_muscles(tmp_path: Path) -> None:
    rrd = tmp_path / "recording.rrd"
    text = (EXAMPLE / "launch.toml").read_text().replace('cwd = ".."', f'cwd = "{EXAMPLE.parent}"')
    text = text.replace('args = ["--driver", "elbow3.driver:Elbow3Driver"]',
                        'args = ["--driver", "elbow3.driver:Elbow3Driver", "--clock", "lockstep", '
                        '"--wait-for", "elbow,recorder", "--duration", "2"]\nmain = true')
    text += f'\n[[process]]\nname = "recorder"\ncommand = "record"\nargs = ["--out", "{rrd}"]\n'
    launch = tmp_path / "launch.toml"
    launch.write_text(text)
    proc = subprocess.run([*CLI, "launch", str(launch), "--duration", "60", "--color", "never"],
                          capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "[limb/elbow] up: 3 muscles" in out, out
    summary = next(line for line in out.splitlines() if "[plant] summary" in line)
    plant = json.loads(summary.split("summary ", 1)[1])
    assert plant["ticks"] == 1000 and plant["applied_commands"] == 1000 and plant["deadline_misses"] == 0, out
    stats = json.loads((tmp_path / "recorder_stats.json").read_text())
    sensors = next(s for key, s in stats["streams"].items() if key.endswith("/elbow/sensors"))
    assert sensors["decoded"] >= 900, stats
