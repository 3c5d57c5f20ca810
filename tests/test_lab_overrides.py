"""The NAME=VALUE items of ``musclenet experiment --set`` and ``musclenet tune --set/--fix``:
one parser, the same errors for both commands."""
from __future__ import annotations

import pytest

from musclenet.nodes.lab.experiment.overrides import parse_sets
from musclenet.nodes.lab.tune.cli import _fixed


def test_sets_are_numbers_by_stripped_key() -> None:
    assert parse_sets(["impacts=3", " mass = 5.5"]) == {"impacts": 3.0, "mass": 5.5}
    assert parse_sets([]) == {}


@pytest.mark.parametrize(("items", "says"), [
    (["impacts"], "--set expects key=value, got 'impacts'"),
    (["impacts=three"], "--set impacts: 'three' is not a number"),
])
def test_bad_sets_are_named(items: list[str], says: str) -> None:
    with pytest.raises(ValueError) as exc:
        parse_sets(items)
    assert str(exc.value) == says


def test_fix_takes_numbers_and_switches_with_the_same_errors() -> None:
    assert _fixed(["c_prime=15", "golgi= True"]) == {"c_prime": 15.0, "golgi": True}
    with pytest.raises(ValueError, match=r"^--fix expects name=value, got 'c_prime'$"):
        _fixed(["c_prime"])
    with pytest.raises(ValueError, match=r"^--fix c_prime: 'x' is not a number$"):
        _fixed(["c_prime=x"])


@pytest.mark.parametrize(("items", "says"), [
    (["impacts=nan"], "--set impacts: 'nan' is not a finite number"),
    (["mass=-inf"], "--set mass: '-inf' is not a finite number"),
    (["=3"], "--set expects key=value, got '=3'"),
])
def test_non_finite_values_and_nameless_items_are_refused(items: list[str], says: str) -> None:
    """``float`` takes "nan" and "inf": a NaN experiment parameter or reflex field would only
    show up later, as a failed run or a NaN metric."""
    with pytest.raises(ValueError) as exc:
        parse_sets(items)
    assert str(exc.value) == says
    with pytest.raises(ValueError, match=r"^--fix c_prime: 'inf' is not a finite number$"):
        _fixed(["c_prime=inf"])


def test_each_experiment_takes_the_overrides_it_knows() -> None:
    """One ``--set`` list serves every experiment of a command (``all``, tune's objective and
    constraints): each takes its own keys and the common ones, and ignores the others'."""
    from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
    from musclenet.nodes.lab.experiment.overrides import experiment_params

    lift, postural = EXPERIMENTS["lift"], EXPERIMENTS["postural"]
    sets = {"mass": 5.0, "impacts": 2.0, "control_hz": 250.0}
    assert experiment_params(lift, sets) == {**lift.params({}), "mass": 5.0, "control_hz": 250.0}
    assert experiment_params(postural, sets)["impacts"] == 2.0
    assert "mass" not in experiment_params(postural, sets)


@pytest.mark.parametrize("value", ["x", "nan", "inf"])
def test_grid_and_space_values_are_numbers_as_set_and_fix_take_them(value: str) -> None:
    """``sweep --grid`` and ``tune --space`` parse their numbers with the same function as
    ``--set``/``--fix`` (``overrides.number``): the same refusals, the same words."""
    from musclenet.nodes.lab.sweep.grid import parse_values
    from musclenet.nodes.lab.tune.space import parse_space

    words = "is not a number" if value == "x" else "is not a finite number"
    with pytest.raises(ValueError) as exc:
        parse_values("impact_force", f"20,{value}")
    assert str(exc.value) == f"--grid impact_force: {value!r} {words}"
    with pytest.raises(ValueError) as exc:
        parse_space([f"c_prime={value}:20"], [])
    assert str(exc.value) == f"--space c_prime: {value!r} {words}"


def test_results_documents_take_numpy_numbers_and_paths() -> None:
    """The one ``json.dumps`` default of results.json, summary.json, map.json and the
    calibration's metrics."""
    import json
    from pathlib import Path

    import numpy as np

    from musclenet.nodes.lab.experiment.aggregate import json_default

    doc = {"a": np.float32(1.5), "b": np.int64(3), "c": Path("runs/x"), "d": np.bool_(True)}
    assert json.loads(json.dumps(doc, default=json_default)) == {"a": 1.5, "b": 3.0, "c": "runs/x", "d": 1.0}


def test_a_scoped_key_sets_one_experiment_and_wins_over_the_bare_key() -> None:
    """``postural.impact_force`` is the postural experiment's strike only; the bare key serves
    every experiment that takes it."""
    from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
    from musclenet.nodes.lab.experiment.overrides import experiment_params

    sets = {"impact_force": 80.0, "postural.impact_force": 55.0, "postural.impact_duration": 0.012}
    postural = experiment_params(EXPERIMENTS["postural"], sets)
    protective = experiment_params(EXPERIMENTS["protective"], sets)
    feedback = experiment_params(EXPERIMENTS["feedback"], sets)
    assert (postural["impact_force"], postural["impact_duration"]) == (55.0, 0.012)
    default_duration = EXPERIMENTS["protective"].defaults["impact_duration"]
    assert (protective["impact_force"], protective["impact_duration"]) == (80.0, default_duration)
    assert "impact_force" not in feedback
    assert EXPERIMENTS["postural"].params({"postural.impacts": 3})["impacts"] == 3


@pytest.mark.parametrize(("sets", "says"), [
    ({"protective.impact_force": 50.0},
     "postural: --set protective.impact_force is scoped to experiment 'protective'"),
    ({"postural.mass": 5.0}, "postural: unknown --set key(s) ['mass']"),
])
def test_one_experiment_refuses_another_scope_and_unknown_scoped_keys(sets: dict[str, float],
                                                                     says: str) -> None:
    from musclenet.nodes.lab.experiment.defs import EXPERIMENTS

    with pytest.raises(ValueError) as exc:
        EXPERIMENTS["postural"].params(sets)
    assert str(exc.value).startswith(says)


@pytest.mark.parametrize("key", ["typo", "lift.impact_force", "nosuch.impacts", "feedback.spacing"])
def test_keys_no_run_experiment_takes_are_refused(key: str) -> None:
    """``experiment all`` and ``tune`` check every override against the experiments they run:
    before, ``experiment all --set typo=1`` was silently ignored."""
    from musclenet.nodes.lab.experiment.overrides import check_overrides

    with pytest.raises(ValueError, match=rf"^--set: \['{key}'\] belong to none of"):
        check_overrides({key: 1.0}, ["protective", "postural", "feedback", "lift"])
    check_overrides({"postural.impact_force": 1.0, "mass": 3.0, "control_hz": 200.0},
                    ["protective", "postural", "feedback", "lift"])
