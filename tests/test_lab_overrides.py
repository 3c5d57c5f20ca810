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
