"""``MujocoDriver``: the simulated Musashi-like arms behind the ``Driver`` interface.

Per physics substep: ``mj_step1`` → elastic-element tension from the fresh tendon lengths and
the motors' wire lengths → tendon motor ``ctrl = −f`` → ``mj_step2`` → motor update (stiffness
law, speed/acceleration/tension limits). Everything per muscle is a NumPy array over all muscles
of both arms. Physical parameters and their reasons: plant/README.md.

Sensors (``read``): tension = elastic-element tension + seeded Gaussian load-cell noise; length
= the motor-side wire length ``w`` (encoder; excludes the elastic elongation) + optional noise;
joint angle = qpos + seeded potentiometer noise (evaluation only).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import mujoco
import numpy as np

from musclenet.plant.driver import (
    BodyPoseState,
    Disturbance,
    Driver,
    DriverError,
    FloatArray,
    LimbDescription,
    LimbState,
    RobotDescription,
)
from musclenet.plant.musashi import muscle_table
from musclenet.plant.musashi.bag import contact_timeconst, load_model
from musclenet.plant.musashi.config import (
    BENT_90,
    DOFS,
    LIMBS,
    MujocoConfig,
    config_from_options,
    default_config,
)
from musclenet.plant.musashi.disturbances import Disturbances, set_bag_contact, sleep_parked
from musclenet.plant.musashi.elastic import ElasticElement
from musclenet.plant.musashi.friction import WireStiction, capstan_kinetic
from musclenet.plant.musashi.impact import ImpactProfile
from musclenet.plant.musashi.kinematics import ArmKinematics
from musclenet.plant.musashi.motor import MotorBank, MotorParams, clip_between, gain_for_bandwidth
from musclenet.protocol.message_base import all_finite


class MujocoDriver(ArmKinematics, Driver):
    """Two simulated 5-DOF arms with 10 wire muscles each (see module docstring; the
    kinematic helpers the posture node uses are ``ArmKinematics``'s)."""

    def __init__(self, config: MujocoConfig | None = None) -> None:
        self.cfg = config or default_config()
        self.table = muscle_table.load()
        self.m = load_model(self.cfg.xml_path, self.cfg.bag_model, self.cfg.bag_handle_mass,
                            self.cfg.bag_link_stiffness, self.cfg.bag_link_dampratio)
        self.m.opt.timestep = 1.0 / self.cfg.physics_hz
        self.elastic = ElasticElement(self.cfg.elastic_f0, self.cfg.elastic_k, self.cfg.max_tension)
        gain = self.cfg.tension_gain if self.cfg.tension_loop_hz is None else gain_for_bandwidth(
            self.cfg.tension_loop_hz, float(self.elastic.stiffness(self.cfg.pretension)))
        self.motor_params = MotorParams(
            self.cfg.t_const, self.cfg.k_stiff, gain,
            self.cfg.v_max, self.cfg.a_max, self.cfg.tau_v,
        )
        self._index_model()
        if self.cfg.tendon_frictionloss is not None:
            self.m.tendon_frictionloss[self.tendon_ids] = self.cfg.tendon_frictionloss
        if self.cfg.tendon_damping is not None:
            self.m.tendon_damping[self.tendon_ids] = self.cfg.tendon_damping
        self.m.actuator_ctrlrange[self.actuator_ids] = (-self.cfg.max_tension, 0.0)
        bag_tc = contact_timeconst(self.m, self.cfg.bag_timeconst)
        if bag_tc < 2.0 / self.cfg.physics_hz:  # MuJoCo would clamp it: not the contact asked for
            raise ValueError(f"the hanging bag's handles are too light for bag_timeconst "
                             f"{self.cfg.bag_timeconst:g} s: contact time constant {bag_tc:g} s "
                             f"is under two physics steps")
        set_bag_contact(self.m, bag_tc, self.cfg.bag_dampratio)
        if self.cfg.sleep_parked:
            sleep_parked(self.m)
        self._scratch = mujoco.MjData(self.m)
        self._body_names = tuple(self.m.body(b).name for b in range(1, self.m.nbody))
        self._pose_data = mujoco.MjData(self.m)
        self._length_limits()
        self._description = self._describe()
        self.d: mujoco.MjData | None = None
        self._active = False
        self._initialised = False

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> MujocoDriver:
        """Build from string options: any scalar ``MujocoConfig`` field (``seed``,
        ``physics_hz``, ``tension_noise``, ...) plus ``posture_<limb>=a,b,c,d,e`` (rad)."""
        return cls(config_from_options(options))

    # ---- model indexing / description ---------------------------------------------------
    def _index_model(self) -> None:
        m = self.m
        name = lambda obj, n: mujoco.mj_name2id(m, obj, n)  # noqa: E731
        self.limb_tendons: dict[str, np.ndarray] = {}
        self.limb_qadr: dict[str, np.ndarray] = {}
        self.limb_dof: dict[str, np.ndarray] = {}
        self.limb_joint_ids: dict[str, np.ndarray] = {}
        self.limb_slice: dict[str, slice] = {}
        tendons, actuators = [], []
        for limb, prefix in LIMBS.items():
            t = [name(mujoco.mjtObj.mjOBJ_TENDON, mu.tendon_name(prefix))
                 for mu in self.table.muscles]
            a = [name(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}_m{mu.number:02d}_motor")
                 for mu in self.table.muscles]
            j = [name(mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}_{s}") for s in DOFS]
            missing = [x for x, i in zip(self.table.names + DOFS, t + j, strict=True) if i < 0]
            if missing or min(a) < 0:
                raise DriverError(f"MJCF lacks {missing or 'actuators'} for limb {limb}")
            start = len(tendons)
            self.limb_slice[limb] = slice(start, start + len(t))
            tendons += t
            actuators += a
            self.limb_tendons[limb] = np.array(t)
            self.limb_joint_ids[limb] = np.array(j)
            self.limb_qadr[limb] = m.jnt_qposadr[j].copy()
            self.limb_dof[limb] = m.jnt_dofadr[j].copy()
        self.tendon_ids = np.array(tendons)
        self.actuator_ids = np.array(actuators)
        self.n = len(tendons)
        # Hot path assumes tendons/actuators 0..n-1 in our order (true for the generated MJCF).
        self._contiguous = bool(
            np.array_equal(self.tendon_ids, np.arange(self.n))
            and np.array_equal(self.actuator_ids, np.arange(self.n))
            and m.nu == self.n
        )

    def _length_limits(self) -> None:
        """Reference/wire length range per muscle from the tendon lengths over the joint range.

        Sampled once on a fixed grid of postures (seed-independent). length_max leaves 20 mm of
        slack; length_min allows holding the largest tension at the shortest path.
        """
        rng = np.random.default_rng(12345)
        lo_all = np.full(self.n, np.inf)
        hi_all = np.full(self.n, -np.inf)
        for limb in LIMBS:
            jr = self.m.jnt_range[self.limb_joint_ids[limb]]
            qs = rng.uniform(jr[:, 0], jr[:, 1], size=(400, len(DOFS)))
            qs = np.vstack([qs, jr[:, 0], jr[:, 1], np.zeros(len(DOFS))])
            sl = self.limb_slice[limb]
            for q in qs:
                L = self.tendon_lengths_at(limb, q)
                lo_all[sl] = np.minimum(lo_all[sl], L)
                hi_all[sl] = np.maximum(hi_all[sl], L)
        hold = float(self.elastic.dn_max) + (self.cfg.max_tension - self.cfg.t_const) / self.cfg.k_stiff
        self.length_min = lo_all - hold - 0.01
        self.length_max = hi_all + 0.02

    def _describe(self) -> RobotDescription:
        limbs = []
        for limb, _prefix in LIMBS.items():
            jr = self.m.jnt_range[self.limb_joint_ids[limb]]
            sl = self.limb_slice[limb]
            limbs.append(LimbDescription(
                name=limb,
                muscle_names=self.table.names,
                muscle_numbers=self.table.numbers,
                joint_names=tuple(f"{LIMBS[limb]}_{s}" for s in DOFS),
                joint_lower=tuple(float(x) for x in jr[:, 0]),
                joint_upper=tuple(float(x) for x in jr[:, 1]),
                length_min=tuple(float(x) for x in self.length_min[sl]),
                length_max=tuple(float(x) for x in self.length_max[sl]),
                max_length_rate=self.cfg.gate_max_rate,  # the gate's bound, not the motor's
                max_tension=self.cfg.max_tension,
                inhibition=self.table.inhibition_indices(),
                antagonists=self.table.antagonist_indices(),
                spring_k=self.elastic.k,
                spring_f0=self.elastic.f0,
            ))
        return RobotDescription(
            robot="musashi",  # served as --robot musashi by default (same name: no warning)
            limbs=tuple(limbs),
            control_hz=self.cfg.control_hz,
            physics_hz=self.cfg.physics_hz,
            extra={
                "length_meaning": "motor-side wire length (encoder), excludes elastic elongation",
                "elastic": {"f0": self.elastic.f0, "k": self.elastic.k,
                            "f_max": self.elastic.f_max},
                "stiffness_control": {"t_const": self.cfg.t_const, "k_stiff": self.cfg.k_stiff},
                "spring_k": self.elastic.k,
                "spring_f0": self.elastic.f0,
                "seed": self.cfg.seed,
            },
        )

    def describe(self) -> RobotDescription:
        return self._description

    # ---- lifecycle ----------------------------------------------------------------------
    def configure(self) -> None:
        if self.d is not None:
            return
        self.d = mujoco.MjData(self.m)
        self.motors = MotorBank(self.motor_params, self.length_min, self.length_max)
        self.l_ref = np.zeros(self.n)
        self.f = np.zeros(self.n)
        self._dn = np.zeros(self.n)
        self._rng = np.random.default_rng(self.cfg.seed)
        self._h = float(self.m.opt.timestep)
        self._motor_every = max(1, int(round(self.cfg.physics_hz / self.cfg.motor_hz)))
        self._motor_h = self._motor_every * self._h
        self._substep = 0
        self._debt = 0.0
        self.dist = Disturbances(self.m, self.d, LIMBS, ImpactProfile(self.cfg.impact_rise_time))
        self.stiction = (None if self.cfg.stiction_ratio == 1.0 else WireStiction(
            self.m.tendon_frictionloss[self.tendon_ids], self.cfg.stiction_ratio, self.cfg.stiction_v))
        # capstan friction (friction.py): the tension-independent part, and the bound's buffer
        self._fric_base = self.m.tendon_frictionloss[self.tendon_ids].copy()
        self._fric = self._fric_base.copy()
        self._tick_views()
        # The elastic law's constants as arrays (array-array ufuncs in the substep loop: cheaper
        # than a Python float operand, same numbers); dn_max is a property that takes a log.
        el = self.elastic
        self._el_k, self._el_f0 = np.full(self.n, el.k), np.full(self.n, el.f0)
        self._el_dn_max, self._zeros = np.full(self.n, el.dn_max), np.zeros(self.n)
        # What every ``_integrate`` call uses, fetched once (the arrays are only changed in
        # place; ``d.ten_length[:n]`` and ``d.ten_velocity[:n]`` are views of MuJoCo's
        # buffers, which do not move).
        d = self.d
        self._loop = (
            self.m, d, self.motors, self._dn, self.f, self.l_ref, self._motor_every,
            self._motor_h, self._el_k, self._el_f0, self._el_dn_max, self._zeros,
            d.ten_length[:self.n] if self._contiguous else None,
            d.ten_velocity[:self.n] if self._contiguous else None, d.ctrl, self.dist,
            self.stiction, self.tendon_ids, self.cfg.friction_per_tension)

    def _tick_views(self) -> None:
        """Per-limb views and indices the per-tick ``write`` and ``_sense`` use (made once:
        ``l_ref``, ``length_min`` and ``length_max`` are only ever changed in place)."""
        self._write_views = {
            limb: (sl.stop - sl.start, self.l_ref[sl], self.length_min[sl], self.length_max[sl])
            for limb, sl in self.limb_slice.items()}
        self._ref_views = tuple((limb, self.l_ref[sl]) for limb, sl in self.limb_slice.items())
        # Every limb's joints in LIMBS order: one noise addition for all of them (same draws,
        # same element-wise arithmetic as one addition per limb).
        qadr = np.concatenate([self.limb_qadr[limb] for limb in LIMBS])
        contiguous = np.array_equal(qadr, np.arange(qadr[0], qadr[0] + len(qadr)))
        self._q_all: slice | np.ndarray = (slice(int(qadr[0]), int(qadr[0]) + len(qadr))
                                           if contiguous else qadr)
        # the joints' angles as one view of MuJoCo's qpos when they are contiguous (its buffer
        # does not move), else gathered per read
        assert self.d is not None
        self._q_view = self.d.qpos[self._q_all] if contiguous else None
        self._sense_slices = tuple(
            (limb, self.limb_slice[limb], slice(k * len(DOFS), (k + 1) * len(DOFS)))
            for k, limb in enumerate(LIMBS))
        self._n_noise = 2 * self.n + len(LIMBS) * len(DOFS)
        cfg = self.cfg
        self._noise_scale = np.concatenate([np.full(self.n, cfg.tension_noise),
                                            np.full(self.n, cfg.length_noise),
                                            np.full(len(qadr), cfg.angle_noise)])

    def activate(self) -> None:
        if self.d is None:
            self.configure()
        if not self._initialised:
            self._initial_state()
            self._initialised = True
        self._active = True

    def deactivate(self) -> None:
        self._active = False  # references stay; physics only advances on read

    def close(self) -> None:
        self._active = False
        self.d = None

    def _initial_state(self) -> None:
        """Command the configured posture with pretension, then let it settle."""
        d = self.d
        assert d is not None
        mujoco.mj_resetData(self.m, d)
        w0 = np.zeros(self.n)
        for limb in LIMBS:
            q = np.asarray(self.cfg.initial_posture.get(limb, BENT_90), dtype=np.float64)
            d.qpos[self.limb_qadr[limb]] = q
            f = self.holding_tensions(limb, q)
            sl = self.limb_slice[limb]
            w0[sl] = self.tendon_lengths_at(limb, q) - self.elastic.elongation(f)
            self.l_ref[sl] = self.reference_lengths_for(limb, q, f)
        np.clip(self.l_ref, self.length_min, self.length_max, out=self.l_ref)
        self.motors.reset(w0)
        if self.stiction is not None:
            self.stiction.reset()
            self.m.tendon_frictionloss[self.tendon_ids] = self.stiction.bound
        mujoco.mj_forward(self.m, d)
        self._integrate(int(round(self.cfg.settle_seconds * self.cfg.physics_hz)))

    # ---- physics ------------------------------------------------------------------------
    def _integrate(self, nsteps: int) -> None:
        (m, d, mot, dn, f, l_ref, every, hm, k, f0, dn_max, zero, ten, vel, ctrl, dist, stick, tids,
         capstan) = self._loop
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        sub, mul, mx, expm1 = np.subtract, np.multiply, np.maximum, np.expm1
        substep = self._substep
        for _ in range(nsteps):
            step1(m, d)
            if stick is not None or capstan:  # the wires' path speeds, for the friction laws
                v = vel if vel is not None else d.ten_velocity[tids]
            if stick is not None:  # stick-slip wire friction: bounds for the next step
                bound = stick.update(v)
                if not capstan:  # with capstan friction the bound is written once, below
                    m.tendon_frictionloss[tids] = bound
            L = ten if ten is not None else d.ten_length[tids]
            mot.yield_to(L, dn_max)  # tension limit: back-drive beyond f_max
            sub(L, mot.w, dn)
            mx(dn, zero, out=dn)  # slack -> 0; yield_to already bounds dn <= dn_max
            mul(dn, k, dn)
            expm1(dn, f)
            mul(f, f0, f)
            if ten is not None:
                np.negative(f, ctrl)
            else:
                ctrl[self.actuator_ids] = -f
            if capstan:  # the friction bounds of the next step follow this step's tensions
                kinetic = capstan_kinetic(self._fric_base, capstan, f, self._fric, v)
                m.tendon_frictionloss[tids] = kinetic if stick is None else stick.set_kinetic(kinetic)
            if dist.impacts:
                dist.step_forces()
            step2(m, d)
            substep += 1
            if substep % every == 0:
                mot.step(f, l_ref, hm)
        self._substep = substep
        mot.enforce_travel()

    def _need_active(self) -> None:
        if not self._active or self.d is None:
            raise DriverError("driver is not active: call configure() and activate() first")

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        self._need_active()
        if not math.isfinite(dt) or dt < 0:
            raise DriverError(f"dt must be finite and >= 0, got {dt}")
        self._debt += dt
        nsteps = math.floor(self._debt / self._h + 1e-9)
        self._debt -= nsteps * self._h
        self._integrate(nsteps)
        return self._sense()

    def _sense(self) -> dict[str, LimbState]:
        d = self.d
        assert d is not None
        n = self.n
        # One draw per read for all sensors keeps the stream reproducible and cheap. Scaled by
        # each sensor's σ in one product, then each reading added into its part of the draw:
        # the same products and sums as f + σ·z (a float sum does not depend on the operands'
        # order), and w + 0·z is w itself when the encoder is exact (w > 0).
        z = self._rng.standard_normal(self._n_noise)
        np.multiply(z, self._noise_scale, z)
        tension, length, q = z[:n], z[n:2 * n], z[2 * n:]
        np.add(tension, self.f, tension)
        np.maximum(tension, self._zeros, out=tension)
        np.add(length, self.motors.w, length)
        np.add(q, d.qpos[self._q_all] if self._q_view is None else self._q_view, q)
        return {limb: _limb_state(tension[sl], length[sl], q[qs])
                for limb, sl, qs in self._sense_slices}

    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Set reference lengths. Wrong limb/shape or non-finite values raise DriverError and
        nothing is applied; finite values outside [length_min, length_max] are clamped.
        Returns the references of every limb after clamping."""
        self._need_active()
        views = self._write_views
        checked: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for limb, cmd in commands.items():
            view = views.get(limb)
            if view is None:
                raise DriverError(f"unknown limb {limb!r}; have {sorted(LIMBS)}")
            size, ref, lo, hi = view
            arr = np.asarray(cmd, dtype=np.float64)
            if arr.shape != (size,):
                raise DriverError(f"{limb}: expected {size} lengths, got {arr.shape}")
            if not all_finite(arr):
                raise DriverError(f"{limb}: reference lengths must be finite, got {arr}")
            checked.append((arr, ref, lo, hi))
        for arr, ref, lo, hi in checked:  # all validated before anything is applied
            clip_between(arr, lo, hi, out=ref)  # length_min < length_max
        return {limb: ref.copy() for limb, ref in self._ref_views}

    def disturb(self, request: Disturbance) -> None:
        self._need_active()
        self.dist.apply(request)

    def body_poses(self) -> BodyPoseState:
        """Every body but the world: ``xpos``/``xquat`` of the state the last ``read`` returned.

        After ``mj_step2`` MuJoCo's ``xpos`` is still that of the state before the last step, so
        forward kinematics of the current ``qpos`` (and mocap poses) runs first, on a data of its
        own: the simulation's data is left exactly as it was.
        """
        self._need_active()
        d, pd = self.d, self._pose_data
        assert d is not None
        pd.qpos[:] = d.qpos
        pd.mocap_pos[:] = d.mocap_pos
        pd.mocap_quat[:] = d.mocap_quat
        mujoco.mj_kinematics(self.m, pd)
        return BodyPoseState(self._body_names, pd.xpos[1:].copy(), pd.xquat[1:].copy())

    # ---- evaluation helpers (not part of the Driver interface) ----------------------------
    @property
    def sim_time(self) -> float:
        """Simulated seconds since activation started (includes the settling time)."""
        return 0.0 if self.d is None else float(self.d.time)

    def joint_angles(self, limb: str) -> FloatArray:
        """Noise-free joint angles (rad) of ``limb`` (ground truth for tests/evaluation)."""
        assert self.d is not None
        return self.d.qpos[self.limb_qadr[limb]].copy()

    def true_tensions(self, limb: str) -> FloatArray:
        """Noise-free elastic-element tensions (N) of ``limb``."""
        return self.f[self.limb_slice[limb]].copy()

    def references(self, limb: str) -> FloatArray:
        """Current reference lengths (m) of ``limb``."""
        return self.l_ref[self.limb_slice[limb]].copy()


_new_object = object.__new__


def _limb_state(tension: FloatArray, length: FloatArray, joint_angle: FloatArray) -> LimbState:
    """``LimbState(tension, length, joint_angle)`` without the frozen dataclass's ``__init__``
    (three ``object.__setattr__`` calls, twice the cost of filling the instance's dict; the
    class checks nothing on construction): the same fields, the same object."""
    state = _new_object(LimbState)
    state.__dict__.update(tension=tension, length=length, joint_angle=joint_angle)
    return state
