"""Everything a driver author runs, from one import path.

In-process, without Zenoh: ``check_driver(driver)`` (the verdicts of ``checks.DRIVER_CHECKS``).
Over the network, against a running plant: ``run_checks(NetworkOptions(...), ProbeConfig())``,
or ``check_plant_process(PlantRun(driver="pkg.mod:Class"))`` to start ``musclenet plant`` with
the driver first (the pytest form). ``musclenet conformance`` is the command (``cli.py``).

Modules: ``checks`` (the pure verdicts and the check lists), ``driver_checks`` (the in-process
checks), ``plausibility`` (units and ranges against the description), ``probe`` /
``probe_checks`` (the network probe), ``harness`` (the pytest form), ``cli``.
"""
from musclenet.plant.conformance.checks import NETWORK_CHECKS, CheckResult, assert_passed
from musclenet.plant.conformance.driver_checks import DRIVER_CHECKS, check_driver
from musclenet.plant.conformance.harness import PlantRun, check_plant_process, run_checks
from musclenet.plant.conformance.probe import ProbeArgumentError, ProbeConfig

__all__ = ["DRIVER_CHECKS", "NETWORK_CHECKS", "CheckResult", "PlantRun", "ProbeArgumentError",
           "ProbeConfig", "assert_passed", "check_driver", "check_plant_process", "run_checks"]
