"""The paper's four experiments as scenario builders, conditions and the paper's numbers.

An experiment turns its parameters (defaults below, ``--set key=value`` overrides) into one
scenario file, plant options and limb options per condition. Nothing below the experiment
runner knows an experiment is running: the plant, the limbs and the posture node only see the
scenario's requests and their own command-line options.

Physical choices made here (documented in docs/experiments.md): the impact is the calibrated
hand strike (``_IMPACT``: 74 N peak over 6.7 ms, 0.20 m from the elbow, toward extension;
until the sixth fit a half-sine of 100 N over 30 ms); "consecutive" impacts are 0.8 s apart
in the protective test and 1.5 s apart in the postural one (the paper gives no spacing; these
leave time to loosen, Δt_loose ≤ 1 s).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# The limb the paper measured, by experiment.
PAPER_LIMB = {"protective": "left_arm", "postural": "left_arm", "feedback": "left_arm",
              "lift": "right_arm", "arcs": "left_arm"}


@dataclass(frozen=True)
class Condition:
    """One run of an experiment: a name, a label, and the reflex parameters (None: off)."""

    name: str
    label: str
    reflex: dict[str, float | bool] | None  # ReflexParams fields, or None for "no reflex"


@dataclass(frozen=True)
class Experiment:
    """An experiment: its parameters, conditions, and how to build each run."""

    name: str
    title: str
    defaults: dict[str, float]
    conditions: tuple[Condition, ...]
    paper: dict[str, dict[str, Any]] = field(default_factory=dict)

    def params(self, overrides: dict[str, float]) -> dict[str, float]:
        """The defaults with ``overrides`` on top: a bare ``KEY`` or this experiment's scoped
        ``NAME.KEY`` (which wins over the bare key; ``split_scope``).

        Raises ``ValueError`` for a key this experiment does not take, or one scoped to another
        experiment.
        """
        bare: dict[str, float] = {}
        scoped: dict[str, float] = {}
        for item, value in overrides.items():
            scope, key = split_scope(item)
            if scope is not None and scope != self.name:
                raise ValueError(f"{self.name}: --set {item} is scoped to experiment {scope!r}")
            (bare if scope is None else scoped)[key] = value
        unknown = (set(bare) | set(scoped)) - set(self.defaults) - set(COMMON_DEFAULTS)
        if unknown:
            raise ValueError(f"{self.name}: unknown --set key(s) {sorted(unknown)}; "
                             f"known: {sorted(set(self.defaults) | set(COMMON_DEFAULTS))}")
        return {**COMMON_DEFAULTS, **self.defaults, **bare, **scoped}

    def takes(self, item: str) -> bool:
        """Whether ``item`` (``KEY`` or ``NAME.KEY``) is a parameter of this experiment."""
        scope, key = split_scope(item)
        return scope in (None, self.name) and (key in self.defaults or key in COMMON_DEFAULTS)

    def build(self, params: dict[str, float], limb: str) -> dict[str, Any]:
        """{"scenario": dict (TOML shape), "posture": {limb: angles}, "duration": s}."""
        return BUILDERS[self.name](params, limb)


def split_scope(item: str) -> tuple[str | None, str]:
    """``"postural.impact_force"`` -> ``("postural", "impact_force")``; ``"impact_force"`` ->
    ``(None, "impact_force")``.

    A bare key serves every experiment a command runs that takes it; a scoped one only the
    experiment it names: to vary one experiment's share of a quantity several name (the
    protective and postural tests share one strike by default) or to shorten one experiment's
    runs (``protective.impacts=1``) inside ``experiment all``, a tuning or a calibration.
    """
    scope, dot, key = item.partition(".")
    return (scope, key) if dot else (None, item)


#: Parameters every experiment takes.
COMMON_DEFAULTS: dict[str, float] = {
    "control_hz": 500.0,  # Hz: sensor frames and Δf sampling (C' is per sample)
    "physics_hz": 1000.0,  # Hz
    "settle": 1.0,  # s of run before the first disturbance
}


def _angles(e_p: float, s_p: float = 0.0) -> list[float]:
    return [s_p, 0.0, 0.0, e_p, 0.0]


def _impacts(limb: str, t0: float, count: int, spacing: float, force: float,
             duration: float, distance: float) -> list[dict[str, Any]]:
    return [{"t": round(t0 + i * spacing, 6), "kind": "impact", "limb": limb, "id": f"impact{i + 1}",
             "params": {"peak_force": force, "duration": duration, "distance": distance}}
            for i in range(int(count))]


def _protective(p: dict[str, float], limb: str) -> dict[str, Any]:
    t0 = p["settle"]
    dist = [{"t": 0.2, "kind": "fix_upper_arm", "limb": limb, "id": "fix"}]
    dist += _impacts(limb, t0, p["impacts"], p["spacing"], p["impact_force"], p["impact_duration"],
                     p["impact_distance"])
    duration = t0 + p["impacts"] * p["spacing"] + p["tail"]
    return {"scenario": {"scenario": {"name": "protective", "duration": duration}, "disturbance": dist},
            "posture": {limb: _angles(p["elbow"], p["shoulder_pitch"])}, "duration": duration}


def _postural(p: dict[str, float], limb: str) -> dict[str, Any]:
    t0 = p["settle"]
    dist = _impacts(limb, t0, p["impacts"], p["spacing"], p["impact_force"], p["impact_duration"],
                    p["impact_distance"])
    duration = t0 + p["impacts"] * p["spacing"] + p["tail"]
    return {"scenario": {"scenario": {"name": "postural", "duration": duration}, "disturbance": dist},
            "posture": {limb: _angles(p["elbow"])}, "duration": duration}


def _feedback(p: dict[str, float], limb: str) -> dict[str, Any]:
    t0 = p["settle"]
    target = {"t": 0.0, "limb": limb, "joint_angle": _angles(p["elbow"]), "duration": 0.0, "feedback": 1}
    drop = {"t": t0, "kind": "drop", "limb": limb, "id": "bag",
            "params": {"mass": p["mass"], "height": p["height"], "distance": p["drop_distance"]}}
    duration = t0 + p["tail"]
    return {"scenario": {"scenario": {"name": "feedback", "duration": duration},
                         "target": [target], "disturbance": [drop]},
            "posture": {limb: _angles(p["elbow"])}, "duration": duration}


def _lift(p: dict[str, float], limb: str) -> dict[str, Any]:
    t_grab, t_lift = 0.5, p["settle"]
    targets = []
    for arm in ("left_arm", "right_arm"):
        targets.append({"t": 0.0, "limb": arm, "joint_angle": _angles(p["elbow_start"]), "duration": 0.0,
                        "feedback": 0})
        targets.append({"t": t_lift, "limb": arm, "joint_angle": _angles(p["elbow_end"]),
                        "duration": p["lift_time"], "feedback": 0})
    dist = [{"t": t_grab, "kind": "dumbbell", "limb": "", "id": "dumbbell", "params": {"mass": p["mass"]}}]
    duration = t_lift + p["lift_time"] + p["tail"]
    start = _angles(p["elbow_start"])
    return {"scenario": {"scenario": {"name": "lift", "duration": duration}, "target": targets,
                         "disturbance": dist},
            "posture": {"left_arm": start, "right_arm": start}, "duration": duration}


def _arcs(p: dict[str, float], limb: str) -> dict[str, Any]:
    """The protective impacts, shortened (beyond the paper: the further arcs, docs/experiments_arcs.md)."""
    built = _protective(p, limb)
    built["scenario"]["scenario"]["name"] = "arcs"
    return built


BUILDERS = {"protective": _protective, "postural": _postural, "feedback": _feedback, "lift": _lift,
            "arcs": _arcs}

#: The hand strike of the protective and postural tests: the sixth fit's (docs/calibration.md,
#: "The sixth fit"), a sharp knock of 74 N over 6.7 ms (its rise, 7.2 ms, is cut to the whole
#: strike: the force rises over all of it and drops at once), 0.20 m from the elbow.
_IMPACT = {"impact_force": 74.4, "impact_duration": 0.00674, "impact_distance": 0.20}

#: The further arcs' settings in the ``arcs`` experiment (docs/experiments_arcs.md says why).
#: Golgi: 150 N is above every static tension of the protective posture (#5 holds ~125 N,
#: #9 ~94 N) and above #9's tension when its stretch reflex triggers (~147 N), but below the
#: ~161 N the reflex contraction then drives it to; 0.3 mm per N gives 3 mm at 160 N.
ARCS_GOLGI: dict[str, float | bool] = {"golgi": True, "golgi_threshold": 150.0, "golgi_gain": 3e-4,
                                       "golgi_relax": 0.010, "golgi_recovery": 0.3}
ARCS_RECIP: dict[str, float | bool] = {"reciprocal": True, "recip_relax": 0.005, "recip_time": 0.5}
ARCS_DELAYS: dict[str, float | bool] = {"stretch_delay": 0.02, "golgi_delay": 0.02, "recip_delay": 0.02}

EXPERIMENTS: dict[str, Experiment] = {
    "protective": Experiment(
        name="protective", title="Protective behaviour at the elbow limit",
        # Upper arm raised forward to horizontal (S-p = -1.57) so that, as in the other three
        # experiments, gravity loads the elbow flexors; see docs/experiments.md for the arm
        # hanging (shoulder_pitch=0), where the flexors are slack and no reflex triggers.
        defaults={"elbow": -0.04, "shoulder_pitch": -1.57, "impacts": 5, "spacing": 0.8, "tail": 1.0,
                  **_IMPACT},
        conditions=(Condition("none", "no reflex", None),
                    Condition("reflex", "reflex (C'=15 N, Δl=10 mm, Δt=0.5 s)",
                              {"c_prime": 15.0, "dl_stretch": 0.010, "dt_loose": 0.5})),
        paper={"none": {"limit_reached": True}, "reflex": {"limit_reached": False}},
    ),
    "postural": Experiment(
        name="postural", title="Postural stability under seven impacts",
        defaults={"elbow": -1.57, "impacts": 7, "spacing": 1.5, "tail": 1.5, **_IMPACT},
        conditions=(Condition("0", "no reflex", None),
                    Condition("1", "Δl=10 mm, Δt=0.5 s", {"dl_stretch": 0.010, "dt_loose": 0.5}),
                    Condition("2", "Δl=10 mm, Δt=1.0 s", {"dl_stretch": 0.010, "dt_loose": 1.0}),
                    Condition("3", "Δl=20 mm, Δt=1.0 s", {"dl_stretch": 0.020, "dt_loose": 1.0})),
        paper={"0": {"drift": 0.023}, "1": {"drift": 0.0079}, "2": {"drift": 0.0025},
               "3": {"drift": 0.0071, "max_tension": 91.7}},
    ),
    "feedback": Experiment(
        name="feedback", title="Joint-angle feedback and a 3.6 kg bag dropped on the forearm",
        defaults={"elbow": -1.57, "mass": 3.6, "height": 0.20, "drop_distance": 0.18, "tail": 6.0},
        conditions=(Condition("0", "no reflex", None),
                    Condition("1", "Δt_loose=1.0 s", {"dt_loose": 1.0}),
                    Condition("2", "Δt_loose=3.0 s", {"dt_loose": 3.0}),
                    Condition("3", "Δt_loose=5.0 s", {"dt_loose": 5.0})),
        paper={"0": {"peak_elbow_pitch": -1.49, "t_conv": 1.81},
               "1": {"peak_elbow_pitch": -1.52, "t_conv": 2.51},
               "2": {"peak_elbow_pitch": -1.50, "t_conv": 4.03},
               "3": {"peak_elbow_pitch": -1.51, "t_conv": 0.42}},
    ),
    "lift": Experiment(
        name="lift", title="Lifting a 10 kg dumbbell with both arms over 1 s",
        defaults={"mass": 10.0, "elbow_start": -0.9, "elbow_end": -1.57, "lift_time": 1.0,
                  "tail": 3.0},
        conditions=(Condition("none", "no reflex", None),
                    Condition("reflex", "reflex (C'=15 N, Δl=10 mm, Δt=0.5 s)",
                              {"c_prime": 15.0, "dl_stretch": 0.010, "dt_loose": 0.5})),
        paper={"none": {"max_tension": 234.0, "final_tension": 132.0},
               "reflex": {"max_tension": 257.0, "final_tension": 86.0}},
    ),
    "arcs": Experiment(
        name="arcs", title="Beyond the paper: Golgi tendon reflex and reciprocal innervation on the "
                           "protective impacts",
        # Short (2 impacts, 0.6 s apart): a condition is ~2.5 s of sim time.
        defaults={"elbow": -0.04, "shoulder_pitch": -1.57, "impacts": 2, "spacing": 0.6, "tail": 0.3,
                  **_IMPACT},
        conditions=(Condition("stretch", "stretch only (the paper's)", {}),
                    Condition("golgi", "+ Golgi", dict(ARCS_GOLGI)),
                    Condition("reciprocal", "+ reciprocal", dict(ARCS_RECIP)),
                    Condition("all", "stretch + Golgi + reciprocal", {**ARCS_GOLGI, **ARCS_RECIP}),
                    Condition("delayed", "all, 20 ms per arc",
                              {**ARCS_GOLGI, **ARCS_RECIP, **ARCS_DELAYS})),
    ),
}


def parameter_keys(names: list[str] | None = None) -> list[str]:
    """The (bare) parameter keys the experiments ``names`` take (all experiments: None), for
    help and errors."""
    chosen = EXPERIMENTS.values() if names is None else [EXPERIMENTS[n] for n in names]
    return sorted(set(COMMON_DEFAULTS).union(*(e.defaults for e in chosen)))
