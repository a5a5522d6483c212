"""The plant: owns MjModel/MjData and ``mj_step``, the control rate, and trial-ending outcomes.

Each control tick runs ``mj_step1`` (positions, velocities, contacts, inertia, bias forces), hands
the state to the controller, writes the returned torques to ``ctrl`` and finishes with ``mj_step2``;
with ``substeps > 1`` the torques are held for that many physics steps (the extra steps are plain
``mj_step``). The plant also applies the pushes (``xfrc_applied`` on the torso, zeroed when the push
ends) and detects the outcomes that end a trial: a fall (pelvis too low or torso too tilted) and a
divergence (MuJoCo's bad-acceleration or bad-control warning, a non-finite controller output, NaN or
huge state). It keeps an audit of everything applied from outside (push impulse, peak actuator force
against the declared limits) so tests can check that the robot walked on its own.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable

import mujoco
import numpy as np

from models import STAND_KEY


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    # Physics steps per control tick: 100 Hz control, exactly 33 ticks per 0.33 s step (why 100 Hz:
    # docs/decisions.md).
    substeps: int = 5
    keyframe: str = STAND_KEY
    min_pelvis_height: float = 0.35  # m: below this the robot has fallen
    max_tilt: float = 0.8  # rad: torso tilt from vertical beyond which the robot has fallen
    max_qvel: float = 1e3  # a state beyond this is a divergence


@dataclasses.dataclass
class Audit:
    """What acted on the robot besides gravity and contact, accumulated over a trial."""

    push_impulse: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # N s
    push_force_time: float = 0.0  # s during which a push force was non-zero
    max_ctrl_ratio: float = 0.0  # max |actuator_force| / limit over the trial (<= 1)


class Plant:
    """Simulation wrapper.

    Args:
      model: compiled model; the robot's root body is ``pelvis``, its torso ``torso``.
      config: plant settings.
    """

    def __init__(self, model: mujoco.MjModel, config: PlantConfig = PlantConfig()):
        self.model = model
        self.config = config
        self.data = mujoco.MjData(model)
        self.root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        self.torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self.key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, config.keyframe)
        if min(self.root, self.torso) < 0:
            raise ValueError("model lacks bodies 'pelvis' / 'torso'")
        if self.key < 0:
            raise ValueError(f"model has no keyframe '{config.keyframe}'")
        self._cos_max_tilt = math.cos(config.max_tilt)
        self._tick_span = model.opt.timestep * config.substeps  # s, a tick's physics steps
        self._inv_ctrl_limit = 1.0 / np.maximum(np.abs(model.actuator_ctrlrange).max(axis=1), 1e-9)
        # Views into self.data, made once (each attribute access builds a new numpy view, ~0.3 us);
        # MjData never reallocates, so they stay valid across reset, mj_setState and stepping.
        d = self.data
        self._qvel, self._act_force, self._ctrl = d.qvel, d.actuator_force, d.ctrl
        self._root_pos, self._torso_mat = d.xpos[self.root], d.xmat[self.torso]
        self._push_force = d.xfrc_applied[self.torso, :3]
        self._ratio = np.zeros(model.nu)
        # Scheduled pushes [start, force, physics steps left, physics steps], in time order, not
        # overlapping. A push acts on exactly round(duration / timestep) physics steps from the
        # first one at or after its start (counted, not compared with an end time: on-grid starts
        # would otherwise gain a step to rounding).
        self._pushes: list[list] = []
        self._push_end = -np.inf
        self._prior_end = -np.inf  # end of the push scheduled before the last one, s
        self.reset()

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.model.opt.timestep * self.config.substeps

    def reset(self) -> None:
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.key)
        mujoco.mj_forward(self.model, self.data)
        self._badqacc = self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC]
        self._badctrl = self.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL]
        self.audit = Audit()
        self._pushes, self._push_end, self._prior_end = [], -np.inf, -np.inf
        self._acting = (
            None  # the push force in xfrc_applied (one of the schedule's arrays), or None
        )
        self.outcome = None  # None while running, else "fall" or "diverged"

    _STATE = mujoco.mjtState.mjSTATE_INTEGRATION

    def snapshot(self):
        """Full integration state (mj_getState) plus the push schedule, audit and outcome."""
        state = np.zeros(mujoco.mj_stateSize(self.model, self._STATE))
        mujoco.mj_getState(self.model, self.data, state, self._STATE)
        return state, copy.deepcopy(
            (self._pushes, self._push_end, self._prior_end, self._acting, self.audit, self.outcome)
        )

    def restore(self, snap) -> None:
        """Return to a :meth:`snapshot` (used by the assumption audit to branch a trial)."""
        state, rest = snap
        mujoco.mj_setState(self.model, self.data, state, self._STATE)
        mujoco.mj_forward(self.model, self.data)
        (self._pushes, self._push_end, self._prior_end, self._acting, self.audit, self.outcome) = (
            copy.deepcopy(rest)
        )

    @property
    def push_end(self) -> float:
        """End time of the scheduled push (``-inf`` if none), s."""
        return self._push_end

    @property
    def prior_end(self) -> float:
        """End time of the push scheduled before the last one (``-inf`` if none), s."""
        return self._prior_end

    def acting_push(self) -> tuple[float, bool] | None:
        """The push acting in the current physics step: ``(end time s, latest)``, ``latest``
        whether it is the last one scheduled (the walk schedules each single-support step's push
        at its start, so a push scheduled earlier, still acting or started late after a shortened
        step, is not the current step's); None if none acts."""
        if self._acting is None or not self._pushes:
            return None
        start, _, _, steps = self._pushes[0]
        return float(start + steps * self.model.opt.timestep), len(self._pushes) == 1

    def schedule_push(self, start: float, duration: float, force: np.ndarray) -> None:
        """Apply a world-frame force (N) at the torso's COM over [start, start + duration) s."""
        self._check_after(start, self._push_end)
        steps = int(round(duration / self.model.opt.timestep))
        self._pushes.append([float(start), np.asarray(force, dtype=float), steps, steps])
        self._prior_end, self._push_end = self._push_end, float(start + duration)

    def replace_pending_push(self, start: float, duration: float, force: np.ndarray) -> None:
        """Replace the last scheduled push, which must not have started (no physics step has
        applied it), by a world-frame force (N) over [start, start + duration) s, under
        `schedule_push`'s rule (no overlap with the push scheduled before it)."""
        if not self._pushes or self._pushes[-1][2] != self._pushes[-1][3]:
            raise ValueError("no scheduled push is pending (none scheduled, or it has started)")
        self._check_after(start, self._prior_end)  # before the schedule changes
        self._pushes.pop()
        self._push_end = self._prior_end
        self.schedule_push(start, duration, force)

    @staticmethod
    def _check_after(start: float, end: float) -> None:
        """A push starting at ``start`` s may not overlap one that ends at ``end`` s."""
        if start < end:
            raise ValueError(f"push at {start} s overlaps the one scheduled to end at {end} s")

    def _push_in_step(self, time: float) -> np.ndarray | None:
        """Advance the push schedule by the physics step that starts at ``time``: the force acting
        in it (None if no push does)."""
        pushes = self._pushes
        while pushes and pushes[0][2] == 0:  # finished
            pushes.pop(0)
        if pushes and time >= pushes[0][0] - 1e-9:
            push = pushes[0]
            push[2] -= 1
            return push[1]
        return None

    def _set_push_force(self, force: np.ndarray | None, n_steps: int) -> None:
        """Write the force of the next ``n_steps`` physics steps (if it changed) and audit it."""
        if force is not self._acting:
            self._push_force[:] = 0.0 if force is None else force
            self._acting = force
        if force is not None:
            span = self.model.opt.timestep * n_steps
            self.audit.push_impulse += force * span
            self.audit.push_force_time += span

    def _pushed_substeps(self, n: int) -> None:
        """``n`` physics steps of a tick that a push overlaps: one ``mj_step(nstep)`` call per run
        of steps with the same force. The step start times repeat MuJoCo's own
        ``time += timestep``."""
        m, d = self.model, self.data
        time, dt = d.time, m.opt.timestep
        run_force, run = self._acting, 0
        for _ in range(n):
            force = self._push_in_step(time)
            if force is not run_force and run:
                self._set_push_force(run_force, run)
                mujoco.mj_step(m, d, run)
                run = 0
            run_force = force
            run += 1
            time += dt
        self._set_push_force(run_force, run)
        mujoco.mj_step(m, d, run)

    def step(self, controller: Callable[[mujoco.MjData], np.ndarray]) -> bool:
        """One control tick. Returns False once the trial has ended (fall or divergence)."""
        if self.outcome is not None:
            return False
        m, d = self.model, self.data
        # The push schedule is consulted only in ticks that a push overlaps.
        upcoming = bool(self._pushes) and self._pushes[0][0] <= d.time + self._tick_span
        pushes = self._acting is not None or upcoming
        if pushes:
            self._set_push_force(self._push_in_step(d.time), 1)
        mujoco.mj_step1(m, d)
        tau = np.asarray(controller(d))
        if not math.isfinite(float(tau.dot(tau))):  # MuJoCo would silently zero a NaN ctrl
            self.outcome = "diverged"
            d.xfrc_applied[:] = 0.0
            return False
        self._ctrl[:] = tau
        mujoco.mj_step2(m, d)
        # Torque motors: actuator_force is the clipped ctrl, constant over the tick's substeps.
        np.abs(self._act_force, out=self._ratio)
        self._ratio *= self._inv_ctrl_limit
        ratio = float(np.maximum.reduce(self._ratio))  # the ufunc itself: ndarray.max adds ~1 us
        if ratio > self.audit.max_ctrl_ratio:
            self.audit.max_ctrl_ratio = ratio
        rest = self.config.substeps - 1
        if pushes and rest:
            self._pushed_substeps(rest)
        elif rest:  # no push in this tick: the remaining substeps in one call
            mujoco.mj_step(m, d, rest)
        # Checked once per tick: NaN and MuJoCo's warning counters persist across the substeps, and
        # a fall seen up to two physics steps late changes nothing.
        self.outcome = self._check()
        if self.outcome is not None:
            d.xfrc_applied[:] = 0.0
            return False
        return True

    def _check(self) -> str | None:
        cfg, qvel = self.config, self._qvel
        speed = float(qvel.dot(qvel))  # NaN-propagating, one call
        bad = self._badqacc.number > 0 or self._badctrl.number > 0
        if bad or not math.isfinite(speed) or speed > cfg.max_qvel**2:
            return "diverged"
        if self._root_pos[2] < cfg.min_pelvis_height:
            return "fall"
        if self._torso_mat[8] < self._cos_max_tilt:  # torso z-axis tilted beyond max_tilt
            return "fall"
        return None
