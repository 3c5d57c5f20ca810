"""Disturbances on the simulated robot: impacts, a dropped bag, a dumbbell pick-up, fixtures.

Each request is applied at the simulation's current time. Bodies the disturbances need (the bag,
the bar, the bar's support) are pre-allocated in the MJCF and parked out of the way with weld
equalities; a request un-parks them. Parameter names, units and defaults are in plant/README.md
and in ``PARAMS`` below (unknown names are rejected so typos do not silently use defaults).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from musclenet.plant.driver import Disturbance, DriverError
from musclenet.plant.musashi.bag import DUMBBELL_BODY, LINK_JOINT, link_damping
from musclenet.plant.musashi.impact import ImpactProfile

# kind -> {param: default}; None means "optional, no default".
PARAMS: dict[str, dict[str, float | None]] = {
    "impact": {"peak_force": 100.0, "duration": 0.03, "distance": 0.20,
               "fx": None, "fy": None, "fz": None},
    "drop": {"mass": 3.6, "height": 0.20, "distance": 0.18},
    "dumbbell": {"mass": 10.0},
    "fix_upper_arm": {},
    "release": {},
}
FOREARM_RADIUS = 0.03  # m, must match the forearm capsule in the MJCF
BAG_TOP_HALF = 0.01  # m, half thickness of the bag top plate in the MJCF
BAR_RADIUS = 0.02  # m, dumbbell capsule radius
SUPPORT_HALF_HEIGHT = 0.02  # m


@dataclass
class _Impact:
    body: int
    local_point: np.ndarray  # in the ulna body frame
    force: np.ndarray  # world peak force vector, N
    t0: float
    duration: float


def _params(req: Disturbance) -> dict[str, float | None]:
    if req.kind not in PARAMS:
        raise DriverError(f"unknown disturbance kind {req.kind!r}; known: {sorted(PARAMS)}")
    allowed = PARAMS[req.kind]
    unknown = sorted(set(req.params) - set(allowed))
    if unknown:
        raise DriverError(f"{req.kind}: unknown params {unknown}; allowed {sorted(allowed)}")
    out = dict(allowed)
    for k, v in req.params.items():
        if not np.isfinite(v):
            raise DriverError(f"{req.kind}: param {k} must be finite, got {v}")
        out[k] = float(v)
    return out


def _relative_quat(body_quat: np.ndarray, frame_xmat: np.ndarray) -> np.ndarray:
    """The quaternion, in a body of world orientation ``body_quat``, of a frame whose world
    rotation matrix is ``frame_xmat``: a grip site given it lies on the hand's frame, so the
    grasp's weld starts satisfied (no jerk at the grasp)."""
    frame = np.zeros(4)
    mujoco.mju_mat2Quat(frame, np.asarray(frame_xmat, dtype=np.float64).reshape(9))
    inv, rel = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(inv, body_quat)
    mujoco.mju_mulQuat(rel, inv, frame)
    return rel


#: the bodies parked until a disturbance request un-parks them
PARKED_BODIES = ("drop_bag", "dumbbell")


def set_bag_contact(m: mujoco.MjModel, timeconst: float, dampratio: float) -> int:
    """Give every contact pair of the dropped bag (any of its geoms against a forearm) the
    solref (``timeconst`` s, ``dampratio``): MuJoCo's spring-damper contact whose stiffness
    falls as 1/timeconst² (a softer bag: a longer contact, a lower peak force) and whose
    damping ratio above 1 makes it lossy without a bounce. Returns how many pairs it set."""
    bag = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "drop_bag")
    n = 0
    for i in range(m.npair):
        if bag in (m.geom_bodyid[m.pair_geom1[i]], m.geom_bodyid[m.pair_geom2[i]]):
            m.pair_solref[i] = (timeconst, dampratio)
            n += 1
    if n == 0:
        raise DriverError("the model has no contact pair of the drop_bag body")
    return n


def sleep_parked(m: mujoco.MjModel) -> None:
    """Let MuJoCo start the parked bodies asleep (its sleeping islands): every ``MjData`` made
    afterwards, and every ``mj_resetData``, skips them until a request moves them.

    A sleeping tree wakes when the user writes its ``qpos``/``qvel`` (``_drop`` and ``_dumbbell``
    do) or an active equality ties it to an awake tree (the grasp). Call before the first
    ``MjData`` of ``m``.
    """
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    for name in PARKED_BODIES:
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        m.tree_sleep_policy[m.body_treeid[body]] = int(mujoco.mjtSleepPolicy.mjSLEEP_INIT)


@dataclass
class _HangingLink:
    """The hanging bag's dumbbell and its spring-damper link (bag.py), as compiled."""

    body: int
    qadr: int
    vadr: int
    mass0: float
    inertia0: np.ndarray
    stiffness: float
    dampratio: float

    @classmethod
    def of(cls, m: mujoco.MjModel) -> _HangingLink | None:
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, DUMBBELL_BODY)
        if body < 0:
            return None
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, LINK_JOINT)
        vadr, mass0, k = int(m.jnt_dofadr[j]), float(m.body_mass[body]), float(m.jnt_stiffness[j])
        return cls(body, int(m.jnt_qposadr[j]), vadr, mass0, m.body_inertia[body].copy(), k,
                   float(m.dof_damping[vadr]) / link_damping(k, mass0, 1.0))

    def set_total_mass(self, m: mujoco.MjModel, total: float, handle: float) -> None:
        """Give the dumbbell ``total`` minus the ``handle`` mass (kg), the link the damping of
        the same damping ratio at that mass (raises DriverError if the handles alone weigh more)."""
        if not total > handle:
            raise DriverError(f"drop: the hanging bag needs mass > its handles' {handle:g} kg")
        mass = total - handle
        m.body_mass[self.body] = mass
        m.body_inertia[self.body] = self.inertia0 * (mass / self.mass0)
        m.dof_damping[self.vadr] = link_damping(self.stiffness, mass, self.dampratio)

    def rest(self, d: mujoco.MjData) -> None:
        """The link at its rest length, at rest relative to the handles."""
        d.qpos[self.qadr] = 0.0
        d.qvel[self.vadr] = 0.0


class Disturbances:
    """Owns the disturbance bodies/equalities of one MjModel/MjData pair."""

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, prefixes: dict[str, str],
                 profile: ImpactProfile | None = None) -> None:
        self.m, self.d = m, d
        self.profile = profile or ImpactProfile()  # the impacts' force profile (impact.py)
        self.prefixes = prefixes  # limb name -> MJCF prefix
        self.impacts: list[_Impact] = []
        b = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        e = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, n)  # noqa: E731
        self.bag_body = b("drop_bag")
        self.bar_body = b("dumbbell")
        self.support_mocap = int(m.body_mocapid[b("bar_support")])
        self.bag_park_eq = e("drop_bag_park")
        self.bar_park_eq = e("dumbbell_park")
        self.grasp_eq = {"left": e("left_grasp"), "right": e("right_grasp")}
        self.fix_eq = {
            p: [e(f"{p}_fix_{j}") for j in ("S_p", "S_r", "S_y")] for p in prefixes.values()
        }
        self.bag_qadr = int(m.jnt_qposadr[m.body_jntadr[self.bag_body]])
        self.bag_vadr = int(m.jnt_dofadr[m.body_jntadr[self.bag_body]])
        self.bar_qadr = int(m.jnt_qposadr[m.body_jntadr[self.bar_body]])
        self.bar_vadr = int(m.jnt_dofadr[m.body_jntadr[self.bar_body]])
        self.bag_mass0 = float(m.body_mass[self.bag_body])
        self.bag_inertia0 = m.body_inertia[self.bag_body].copy()
        self.link = _HangingLink.of(m)  # None for the rigid bag (bag.py)
        self.bar_mass0 = float(m.body_mass[self.bar_body])
        self.bar_inertia0 = m.body_inertia[self.bar_body].copy()
        self.support_park = d.mocap_pos[self.support_mocap].copy()
        self._contacts(False)
        self.bar_site = {
            "left": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "bar_grip_left"),
            "right": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "bar_grip_right"),
        }
        self.hand_site = {
            s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{s}_grip") for s in ("left", "right")
        }
        # The bar's grip sites get their orientation at each grasp; the compiler marked them as
        # sharing the bar's (identity quat), which would make MuJoCo ignore ``site_quat``.
        for site in self.bar_site.values():
            m.site_sameframe[site] = int(mujoco.mjtSameFrame.mjSAMEFRAME_NONE)

    # ---- helpers -------------------------------------------------------------------------
    def _prefix(self, limb: str) -> str:
        if limb not in self.prefixes:
            raise DriverError(f"disturbance needs limb in {sorted(self.prefixes)}, got {limb!r}")
        return self.prefixes[limb]

    def _id(self, obj: mujoco.mjtObj, name: str) -> int:
        return mujoco.mj_name2id(self.m, obj, name)

    def _forearm_point(self, prefix: str, distance: float) -> tuple[int, np.ndarray, np.ndarray]:
        """(ulna body id, local point, world point) at ``distance`` m from the elbow."""
        body = self._id(mujoco.mjtObj.mjOBJ_BODY, f"{prefix}_ulna")
        local = np.array([0.0, 0.0, -distance])
        world = self.d.xpos[body] + self.d.xmat[body].reshape(3, 3) @ local
        return body, local, world

    # ---- requests -------------------------------------------------------------------------
    def apply(self, req: Disturbance) -> None:
        """Start the disturbance ``req`` now (raises DriverError on a bad request)."""
        p = _params(req)
        mujoco.mj_kinematics(self.m, self.d)  # up-to-date poses for placing things
        getattr(self, f"_{req.kind}")(req.limb, p)

    def _impact(self, limb: str, p: dict[str, float | None]) -> None:
        prefix = self._prefix(limb)
        distance, duration = float(p["distance"]), float(p["duration"])
        if not 0.0 <= distance <= 0.3 or duration <= 0:
            raise DriverError("impact: distance must be in [0, 0.3] m and duration > 0 s")
        body, local, world = self._forearm_point(prefix, distance)
        explicit = [p[k] for k in ("fx", "fy", "fz")]
        if any(v is not None for v in explicit):
            force = np.array([0.0 if v is None else float(v) for v in explicit])
        else:
            # Direction that extends the elbow: positive E-p rotation moves the point along
            # axis × r (E-p increases toward 0 = extension).
            jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}_E_p")
            axis = self.d.xaxis[jid]
            r = world - self.d.xanchor[jid]
            direction = np.cross(axis, r)
            direction /= np.linalg.norm(direction)
            force = float(p["peak_force"]) * direction
        self.impacts.append(_Impact(body, local, force, float(self.d.time), duration))

    def _drop(self, limb: str, p: dict[str, float | None]) -> None:
        prefix = self._prefix(limb)
        mass, height, distance = float(p["mass"]), float(p["height"]), float(p["distance"])
        if mass <= 0 or height < 0 or not 0.0 <= distance <= 0.3:
            raise DriverError("drop: need mass > 0 kg, height >= 0 m, distance in [0, 0.3] m")
        _, _, world = self._forearm_point(prefix, distance)
        if self.link is None:
            self.m.body_mass[self.bag_body] = mass
            self.m.body_inertia[self.bag_body] = self.bag_inertia0 * (mass / self.bag_mass0)
        else:
            self.link.set_total_mass(self.m, mass, self.bag_mass0)
            self.link.rest(self.d)  # released in free fall: the fabric at its rest length
        self.d.eq_active[self.bag_park_eq] = 0
        q = self.d.qpos[self.bag_qadr:self.bag_qadr + 7]
        q[:3] = world + np.array([0.0, 0.0, FOREARM_RADIUS + height + BAG_TOP_HALF])
        q[3:] = (1.0, 0.0, 0.0, 0.0)
        self.d.qvel[self.bag_vadr:self.bag_vadr + 6] = 0.0
        self._contacts(True)

    def _contacts(self, on: bool) -> None:
        """Contacts exist only for the bag and the bar: off while both are parked (speed)."""
        bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        flags = int(self.m.opt.disableflags)
        self.m.opt.disableflags = (flags & ~bit) if on else (flags | bit)

    def _dumbbell(self, limb: str, p: dict[str, float | None]) -> None:
        mass = float(p["mass"])
        if mass <= 0:
            raise DriverError("dumbbell: mass must be > 0 kg")
        pl = self.d.site_xpos[self.hand_site["left"]].copy()
        pr = self.d.site_xpos[self.hand_site["right"]].copy()
        span = pl - pr
        half = 0.5 * float(np.linalg.norm(span))
        centre = 0.5 * (pl + pr)
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, span)
        self.m.body_mass[self.bar_body] = mass
        self.m.body_inertia[self.bar_body] = self.bar_inertia0 * (mass / self.bar_mass0)
        for side, z in (("left", half), ("right", -half)):
            self.m.site_pos[self.bar_site[side]] = (0.0, 0.0, z)
            self.m.site_quat[self.bar_site[side]] = _relative_quat(
                quat, self.d.site_xmat[self.hand_site[side]])
        self.d.eq_active[self.bar_park_eq] = 0
        q = self.d.qpos[self.bar_qadr:self.bar_qadr + 7]
        q[:3] = centre
        q[3:] = quat
        self.d.qvel[self.bar_vadr:self.bar_vadr + 6] = 0.0
        # The support carries the bar until the hands lift it off.
        self.d.mocap_pos[self.support_mocap] = centre - np.array(
            [0.0, 0.0, BAR_RADIUS + SUPPORT_HALF_HEIGHT]
        )
        for eq in self.grasp_eq.values():
            self.d.eq_active[eq] = 1
        self._contacts(True)

    def _fix_upper_arm(self, limb: str, p: dict[str, float | None]) -> None:
        prefix = self._prefix(limb)
        for eq, j in zip(self.fix_eq[prefix], ("S_p", "S_r", "S_y"), strict=True):
            jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}_{j}")
            adr = self.m.jnt_qposadr[jid]
            self.m.eq_data[eq, 0] = self.d.qpos[adr] - self.m.qpos0[adr]
            self.d.eq_active[eq] = 1

    def _release(self, limb: str, p: dict[str, float | None]) -> None:
        if limb:
            prefix = self._prefix(limb)
            for eq in self.fix_eq[prefix]:
                self.d.eq_active[eq] = 0
            return
        for eqs in self.fix_eq.values():
            for eq in eqs:
                self.d.eq_active[eq] = 0
        self.impacts.clear()
        self.park()

    def park(self) -> None:
        """Put the bag, bar and support back to their parking places (qpos0)."""
        m, d = self.m, self.d
        for qadr, vadr, eq in ((self.bag_qadr, self.bag_vadr, self.bag_park_eq),
                               (self.bar_qadr, self.bar_vadr, self.bar_park_eq)):
            d.qpos[qadr:qadr + 7] = m.qpos0[qadr:qadr + 7]
            d.qvel[vadr:vadr + 6] = 0.0
            d.eq_active[eq] = 1
        if self.link is not None:
            self.link.rest(d)
        for eq in self.grasp_eq.values():
            d.eq_active[eq] = 0
        d.mocap_pos[self.support_mocap] = self.support_park
        self._contacts(False)

    # ---- per substep --------------------------------------------------------------------
    def step_forces(self) -> None:
        """Set ``xfrc_applied`` for the impacts active at the current time (cheap if none)."""
        if not self.impacts:
            return
        d = self.d
        t = float(d.time)
        touched: set[int] = set()
        alive: list[_Impact] = []
        for imp in self.impacts:
            if imp.body not in touched:
                d.xfrc_applied[imp.body] = 0.0
                touched.add(imp.body)
            s = (t - imp.t0) / imp.duration
            if s > 1.0:
                continue
            alive.append(imp)
            if s < 0.0:
                continue
            f = imp.force * self.profile.fraction(t - imp.t0, imp.duration)
            point = d.xpos[imp.body] + d.xmat[imp.body].reshape(3, 3) @ imp.local_point
            d.xfrc_applied[imp.body, :3] += f
            d.xfrc_applied[imp.body, 3:] += np.cross(point - d.xipos[imp.body], f)
        self.impacts = alive
        if not alive:
            for b in touched:
                d.xfrc_applied[b] = 0.0
