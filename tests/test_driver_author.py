"""The driver author's path (issue 19): imports, descriptions, and the checks that catch unit,
sign and naming mistakes, through the API and against real plant processes on loopback."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import driver_mistakes as dm
import pytest
from net_helpers import free_port, network, register_controller

from musclenet.plant.conformance.checks import check_driver, format_table, plant_info_issues
from musclenet.plant.conformance.harness import PlantRun, check_plant_process
from musclenet.plant.conformance.probe import ProbeConfig
from musclenet.plant.driver import LimbDescription, RobotDescription, steps_per_tick
from musclenet.plant.drivers.mock import MockDriver
from musclenet.plant.registry import DriverSpecError, resolve
from musclenet.protocol.messages import PlantInfo

TESTS = Path(__file__).resolve().parent
EXAMPLES = TESTS.parent / "deploy" / "examples"
CONSOLE = Path(sys.executable).parent / "musclenet"  # the console script, as a user runs it
CLI = [sys.executable, "-m", "musclenet.nodes.cli"]


def _by_name(results):
    return {r.name: r for r in results}


# ---- naming the driver ---------------------------------------------------------------------
def test_resolve_says_what_is_wrong_with_the_name() -> None:
    with pytest.raises(DriverSpecError, match="has no 'MockDrive'; Driver subclasses defined there: "
                                              r"\['MockDriver'\]"):
        resolve("musclenet.plant.drivers.mock:MockDrive")
    with pytest.raises(DriverSpecError, match="is a function, not a class"):
        resolve("musclenet.plant.registry:resolve")
    with pytest.raises(DriverSpecError, match="does not derive from musclenet.plant.driver.Driver"):
        resolve("musclenet.plant.registry:DriverSpecError")
    with pytest.raises(DriverSpecError, match="No module named 'no_such_lab'"):
        resolve("no_such_lab.driver:X")


@pytest.mark.parametrize("command", [[str(CONSOLE)], [sys.executable, "-m", "musclenet"]],
                         ids=["console-script", "python-m-musclenet"])
def test_the_driver_is_imported_from_the_working_directory(command: list[str]) -> None:
    """docs/drivers.md §6: `cd deploy/examples; musclenet plant --driver elbow3.driver:Elbow3Driver`."""
    assert Path(command[0]).exists(), command
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([*command, "plant", "--driver", "elbow3.driver:Elbow3Driver",
                           "--robot", "elbow3", "--duration", "0.02",
                           "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          cwd=EXAMPLES, env=env, capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "serving Elbow3Driver under musclenet/elbow3/" in out and "warning" not in out, out


# ---- describing the robot --------------------------------------------------------------------
def test_robot_description_names_the_field_that_is_wrong() -> None:
    limb = MockDriver().describe().limbs[0]
    with pytest.raises(TypeError, match="robot"):
        RobotDescription(limbs=(limb,), control_hz=500.0, physics_hz=500.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="RobotDescription.robot 'My Robot' must be a key segment"):
        RobotDescription(robot="My Robot", limbs=(limb,), control_hz=500.0, physics_hz=500.0)
    with pytest.raises(TypeError, match=r"limbs\[0\] is a dict"):
        RobotDescription(robot="r", limbs=({"name": "x"},), control_hz=500.0, physics_hz=500.0)  # type: ignore[arg-type]
    assert RobotDescription(robot="r", limbs=[limb], control_hz=500.0, physics_hz=2000.0).limbs == (limb,)
    with pytest.raises(TypeError, match="max_tension"):
        LimbDescription(name="x", muscle_names=("a",), muscle_numbers=(1,), joint_names=(), joint_lower=(),
                        joint_upper=(), length_min=(0.1,), length_max=(0.2,), max_length_rate=0.1)  # type: ignore[call-arg]


def test_physics_must_be_a_whole_multiple_of_control() -> None:
    assert steps_per_tick(500.0, 2000.0) == 4 and steps_per_tick(500.0, 500.0) == 1
    for control, physics in ((500.0, 100.0), (300.0, 2000.0)):
        with pytest.raises(ValueError, match="must be a whole multiple"):
            steps_per_tick(control, physics)
    proc = subprocess.run([*CLI, "plant", "--driver", "mock", "--physics-hz", "100", "--control-hz", "500",
                           "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "physics_hz (100) must be a whole multiple (>= 1) of control_hz (500)" \
        in proc.stdout, proc.stdout + proc.stderr


def test_names_given_as_lists_pass_describe() -> None:
    results = _by_name(check_driver(dm.ListNamesDriver))
    assert results["describe"].status == "PASS", format_table(results.values())


# ---- plausibility: the unit and sign mistakes ------------------------------------------------
@pytest.mark.parametrize(("driver", "says"), [
    (dm.MmLengthDriver, "length of "),
    (dm.NegativeTensionDriver, "is negative"),
    (dm.DegreesDriver, "is it in degrees?"),
])
def test_driver_checks_name_the_unit_or_sign_mistake(driver, says: str) -> None:
    results = _by_name(check_driver(driver))
    plaus = results["plausible_values"]
    assert plaus.status == "FAIL" and says in plaus.detail, format_table(results.values())
    assert results["read_shapes"].status == "PASS"  # the shapes are right: only the values are wrong


def test_mm_lengths_are_called_mm() -> None:
    detail = _by_name(check_driver(dm.MmLengthDriver))["plausible_values"].detail
    assert "= 250 m, outside the declared" in detail and "is it in mm?" in detail, detail


def test_plant_info_robot_must_be_the_served_robot() -> None:
    d = dm.MyRobotDriver().describe()
    info = PlantInfo(robot=d.robot, limbs=d.limbs, control_hz=d.control_hz, physics_hz=d.physics_hz)
    issues = plant_info_issues(info, robot="musashi")
    assert issues == ["PlantInfo.robot is 'myrobot' but the plant answers under robot 'musashi': "
                      "PlantInfo.robot must be the robot segment of the plant's keys ('musashi')"]
    assert plant_info_issues(replace(info, robot="musashi"), robot="musashi") == []


# ---- against plant processes -------------------------------------------------------------------
def test_a_mm_driver_fails_network_conformance_by_name() -> None:
    run = PlantRun(driver="driver_mistakes:MmLengthDriver", clock="lockstep", env={"PYTHONPATH": str(TESTS)})
    cfg = ProbeConfig(wait_s=30.0, window_s=0.3, skip=frozenset({"watchdog", "invalid_commands"}))
    results = _by_name(check_plant_process(run, cfg))
    plaus = results["plausible_values"]
    assert plaus.status == "FAIL" and "is it in mm?" in plaus.detail, format_table(results.values())
    assert results["frame_shape"].status == "PASS" and results["plant_process"].status == "PASS"


def test_robot_name_mismatch_wrong_limb_and_watchdog_are_explained(monkeypatch: pytest.MonkeyPatch) -> None:
    """The driver calls its robot `myrobot`; the plant serves it under the `--robot` default."""
    monkeypatch.setenv("PYTHONPATH", str(TESTS))  # for the plant process: driver_mistakes
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "driver_mistakes:MyRobotDriver", "--watchdog", "0.25",
                          hub=True)
        line = plant.wait_line("[plant] warning", 60)
        assert "calls its robot 'myrobot', but it is served as 'musashi'" in line, line

        def probe(*args: str, wait: float = 20.0) -> subprocess.CompletedProcess[str]:
            # the wait for the plant's info is not what is tested: a loaded machine may take
            # seconds to answer; only the probe aimed at a robot nobody serves waits it out
            return subprocess.run([*CLI, "conformance", "--connect", net.hub, "--wait", str(wait), *args],
                                  capture_output=True, text=True, timeout=90)

        aimed = probe("--robot", "myrobot", wait=2.0)
        assert aimed.returncode == 1, aimed.stdout
        assert "no reply on musclenet/myrobot/plant/info" in aimed.stdout
        advice = ("but a plant answers under robot 'musashi' (musclenet/musashi/plant/info): "
                  "use --robot musashi (or start the plant with --robot myrobot)")
        assert advice in aimed.stdout, aimed.stdout
        wrong_limb = probe("--limb", "tail")
        assert wrong_limb.returncode == 2, wrong_limb.stdout
        assert "--limb 'tail' is not a limb of this plant; it has ['left_arm', 'right_arm']" \
            in wrong_limb.stdout
        assert "plant_info  FAIL" not in wrong_limb.stdout
        wrong_watchdog = probe("--watchdog", "0.1")
        assert wrong_watchdog.returncode == 2, wrong_watchdog.stdout
        assert "the plant says its watchdog is 0.25 s" in wrong_watchdog.stdout


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_an_idle_lockstep_plant_waits_for_its_first_controller_without_burning_a_core() -> None:
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "mock", "--clock", "lockstep", hub=True)
        plant.wait_line("waiting for a first controller", 60)
        c0, t0 = _cpu_s(plant.pid), time.monotonic()
        time.sleep(2.0)
        used, wall = _cpu_s(plant.pid) - c0, time.monotonic() - t0
        print(f"\nidle lockstep plant: {used:.3f} s CPU in {wall:.2f} s wall")
        assert used < 0.25 * wall, f"{used:.2f} s CPU in {wall:.2f} s: the idle plant spins"
        assert "[plant] running" not in plant.output  # no tick yet
        session = net.session()
        handles = register_controller(session, "ctl", ("command:left_arm",))
        plant.wait_line("[plant] running lockstep", 30)
        for h in handles:
            h.undeclare()
        assert plant.stop() == 0, plant.output


def test_a_driver_error_while_running_stops_the_plant_cleanly_with_exit_code_5() -> None:
    env = {**os.environ, "PYTHONPATH": str(TESTS)}
    proc = subprocess.run([*CLI, "plant", "--driver", "driver_mistakes:BusTimeoutDriver",
                           "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          env=env, capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 5, out
    assert "driver_error: DriverError: CAN bus: no answer from motor board 2 within 1 ms; stopping" in out
    assert "Traceback" not in out and "[plant] summary" in out, out
    proc = subprocess.run([*CLI, "plant", "--driver", "driver_mistakes:NoBusDriver",
                           "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          env=env, capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 5 and "Traceback" not in out, out
    assert "the driver could not start: DriverError: cannot open /dev/ttyUSB0: no such device" in out, out


def test_a_plant_behind_the_wall_clock_still_applies_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    """A 3 ms read at 500 Hz: every tick is late; the plant must take the limb's commands anyway
    (it used to take none while late, and the watchdog held the limb)."""
    monkeypatch.setenv("PYTHONPATH", str(TESTS))
    with network() as net:
        # a 1 s watchdog: a limb starved of CPU on a loaded machine may well be silent for
        # the default 0.1 s; a plant that takes no command while late holds it either way
        plant = net.start("plant", "plant", "--driver", "driver_mistakes:SlowReadDriver", "--duration", "1",
                          "--wait-for", "left_arm", "--watchdog", "1", hub=True)
        limb = net.start("limb", "limb", "--limb", "left_arm")
        assert plant.wait(60) == 0, net.dump()
        summary = json.loads(plant.wait_line("[plant] summary", 5).split("summary ", 1)[1])
        assert summary["ticks"] == 500 and summary["tick_period_us"]["p50"] > 3000, summary
        assert limb.stop() == 0, net.dump()
        sent = json.loads(limb.wait_line("summary", 5).split("summary ", 1)[1])["commands"]
        # every command the limb sent was taken (how many it could send is the machine's
        # speed): at most the last one or two came after the plant's last tick
        assert sent > 0 and sent - 2 <= summary["applied_commands"] <= sent, (sent, summary)
        assert summary["stale_commands"] == 0, summary
        assert "watchdog_hold" not in plant.output, plant.output
