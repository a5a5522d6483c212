"""One walk of the full-body biped: plant + walking controller + pushes, with its step-to-step
record.

The loop is the only place where the pieces meet: the plant steps the physics, the controller turns
the state into torques, and at the start of every single-support step one push is drawn (from the
trial's own random generator) and scheduled on the plant. Nothing else touches the simulation.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import mujoco
import numpy as np

from controllers import hlip
from controllers.step_event import StepEvent
from controllers.timing.walking import TimedWalkingController
from controllers.walking import WalkConfig, WalkingController
from testbed.sim.plant import Plant, PlantConfig
from testbed.sim.pushes import Push, PushConfig, hlip_image, push_force, sample_push


@dataclasses.dataclass(frozen=True)
class WalkSpec:
    v_des: tuple[float, float] = (0.0, 0.0)  # desired velocity, m/s, global frame
    seconds: float = 10.0  # simulated time, s
    dmax: float = 0.0  # push size: COM velocity change radius, m/s (0: no pushes)
    max_steps: int | None = None  # stop after this many impacts
    walk: WalkConfig = WalkConfig()
    plant: PlantConfig = PlantConfig()


@dataclasses.dataclass
class WalkResult:
    outcome: str  # "ok", "fall" or "diverged"
    seconds_walked: float
    events: list[StepEvent]
    pushes: list[Push]  # pushes[j] acted during single-support step j (step j ends at events[j])
    push_images: np.ndarray  # (len(pushes), 4) HLIP image of each push
    com_times: np.ndarray  # (n,) s, sampled every control tick (Plant.dt)
    com_path: np.ndarray  # (n, 3) m
    audit: object
    qp_failures: int
    wall_seconds: float = 0.0


class Walker:
    """A walk in progress: plant + controller + one push per single-support step.

    ``run_until`` advances it; ``snapshot``/``restore`` branch it (the assumption audit restores a
    pre-impact state and re-simulates the next step under fresh pushes by swapping ``rng``; in the
    timing-aware arm it restores a commit, `snapshot_at_commit`, and replaces a push still pending
    there, `replace_pending_push`).

    Args:
      model: compiled robot or scene model.
      spec: what to walk.
      rng: random generator of the pushes.
      footstep_filter: optional DTCBF filter passed to the controller.
      timing_guard: optional safety-aware timing adaptation passed to the controller.
      on_tick: called after every control tick (e.g. a video recorder); must not modify the state.
      timing_commit: optional `controllers.timing.commit.TimingCommit`: the timing-aware arm's
        controller (`controllers.timing.walking.TimedWalkingController`) instead of the filter.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        spec: WalkSpec,
        rng: np.random.Generator,
        footstep_filter=None,
        on_tick: Callable[[mujoco.MjData, WalkingController], None] | None = None,
        timing_guard=None,
        timing_commit=None,
    ):
        self.spec, self.rng, self.on_tick = spec, rng, on_tick
        self.plant = Plant(model, spec.plant)
        if timing_commit is not None:
            self.controller = TimedWalkingController(
                model, spec.walk, spec.v_des, timing_commit, lambda: self.plant.acting_push()
            )
        else:
            self.controller = WalkingController(
                model,
                spec.walk,
                v_des=spec.v_des,
                footstep_filter=footstep_filter,
                timing_guard=timing_guard,
            )
        self.lam, self.t_ssp = spec.walk.gait.hlip.lam, spec.walk.gait.hlip.t_ssp
        self.push_config = PushConfig(spec.dmax, t_ssp=self.t_ssp)
        self.pushes: list[Push] = []
        self._step_seen = -1  # index of the single-support step whose push is scheduled
        self._times: list[float] = []
        self._path: list[np.ndarray] = []
        self._ticks = 0
        self._n_ticks = int(round(spec.seconds / self.plant.dt))
        self.wall_seconds = 0.0

    @property
    def done(self) -> bool:
        max_steps = self.spec.max_steps
        return (
            self.plant.outcome is not None
            or self._ticks >= self._n_ticks
            or (max_steps is not None and len(self.controller.events) >= max_steps)
        )

    def run_until(self, n_events: int | None = None) -> None:
        """Advance until ``n_events`` impacts have happened (None: to the end) or the walk ends."""
        wall = time.perf_counter()
        controller = self.controller
        while not self.done and (n_events is None or len(controller.events) < n_events):
            self._tick()
        self.wall_seconds += time.perf_counter() - wall

    def run_until_commits(self, n: int) -> None:
        """Advance until the controller has made ``n`` commits (the timing-aware arm's
        `TimedWalkingController.commits`) or the walk ends."""
        wall = time.perf_counter()
        controller = self.controller
        while not self.done and len(controller.commits) < n:
            self._tick()
        self.wall_seconds += time.perf_counter() - wall

    def snapshot_at_commit(self, n: int):
        """Advance through the tick in which the controller makes its ``n``-th commit (the
        timing-aware arm: one per single-support step, so in step ``n - 1``) and return the
        snapshot from the start of that tick (after its push draw, before its physics); None if
        the walk ended first or in that tick.

        Restored, the tick makes the same commit again (the controller is a function of the state
        and its own memory), from the push schedule that the commit saw: a push still pending at the
        commit can be replaced first (`replace_pending_push`), and the replacement may then start
        in any physics step of the tick. The walk to step ``n - 1`` is not snapshotted; from there
        every tick is (about half a tick's cost each).
        """
        return self._snapshot_before(n, lambda: len(self.controller.commits))

    def snapshot_at_last_decision(self, n: int):
        """Advance until the step of the controller's ``n``-th commit has ended (its impact, the
        next commit, or the walk's end) and return the snapshot from the start of the tick that
        made that step's last decision (the commit's tick when nothing was re-decided); None if the
        walk ended before the commit or in the decision's tick.

        Restored, the tick makes the same decision again (as `snapshot_at_commit`). No decision of
        that step follows it, whatever pushes come later: the re-decision ticks are fixed by the
        decisions already made (`TimedWalkingController`: every ``replan_every`` ticks until the
        footstep freezes).
        """
        self.run_until(n - 1)
        wall = time.perf_counter()
        controller, last = self.controller, None
        while not self.done:
            commits = controller.commits
            if len(commits) >= n and len(controller.events) > commits[n - 1].step:
                break  # the step's impact: no decision of it comes later
            self._schedule_push()
            before, count = self.snapshot(), controller.decisions
            self._tick()
            if controller.decisions > count and len(controller.commits) == n:
                last = before if self.plant.outcome is None else None
        self.wall_seconds += time.perf_counter() - wall
        return last

    def snapshot_at_touchdown(self, n: int):
        """Advance through the tick that records the impact ending the step of the controller's
        ``n``-th commit (step ``n - 1``) and return the snapshot from the start of that tick;
        None if the walk ended first or in that tick. Restored, the tick records the same impact
        again."""
        return self._snapshot_before(n, lambda: len(self.controller.events))

    def _snapshot_before(self, n: int, count) -> object:
        """Walk to step ``n - 1``, then tick by tick (each snapshotted) until ``count()`` reaches
        ``n``; the snapshot from the start of that tick, or None if the walk ended first or in
        it."""
        self.run_until(n - 1)
        wall = time.perf_counter()
        before = None
        while not self.done and count() < n:
            self._schedule_push()
            before = self.snapshot()
            self._tick()
        self.wall_seconds += time.perf_counter() - wall
        return before if count() >= n and self.plant.outcome is None else None

    def replace_pending_push(self, push: Push) -> None:
        """Replace this single-support step's push, scheduled and not yet started, by ``push``
        (``push.start`` s after the step's start; as in the walk, a start already past begins
        now, and one before the end of an earlier step's push still acting waits for it) on the
        plant and in `pushes`."""
        controller, plant = self.controller, self.plant
        start = max(controller.t_step + push.start, plant.prior_end, plant.data.time)
        push = push._replace(start=start - controller.t_step)
        plant.replace_pending_push(start, push.duration, push_force(push, controller.robot.mass))
        self.pushes[-1] = push

    def _schedule_push(self) -> None:
        """At the first tick of a single-support step, its push drawn and scheduled (once)."""
        plant, controller = self.plant, self.controller
        step_now = len(controller.events) if controller.phase == "single" else -1
        if step_now > self._step_seen and self.spec.dmax > 0:
            push = sample_push(self.rng, self.push_config)
            # The step began inside the last tick: a push drawn to start before now starts now. A
            # step cut short by timing adaptation may end before its push is over: that push
            # completes, and this step's push waits for it. Either way it acts whole, recorded at
            # its actual start.
            start = max(controller.t_step + push.start, plant.push_end, plant.data.time)
            push = push._replace(start=start - controller.t_step)
            plant.schedule_push(start, push.duration, push_force(push, controller.robot.mass))
            self.pushes.append(push)
            self._step_seen = step_now

    def _tick(self) -> None:
        """One control tick: this step's push (`_schedule_push`), the plant's step and the tick's
        record."""
        self._schedule_push()
        plant, controller = self.plant, self.controller
        plant.step(controller)
        self._times.append(plant.data.time)
        self._path.append(controller.robot.com_position(plant.data))
        self._ticks += 1
        if self.on_tick is not None:
            self.on_tick(plant.data, controller)

    def snapshot(self):
        return (
            self.plant.snapshot(),
            self.controller.snapshot(),
            list(self.pushes),
            self._step_seen,
            list(self._times),
            list(self._path),
            self._ticks,
        )

    def restore(self, snap) -> None:
        plant, controller, pushes, seen, times, path, ticks = snap
        self.plant.restore(plant)
        self.controller.restore(controller)
        self.pushes, self._step_seen = list(pushes), seen
        self._times, self._path, self._ticks = list(times), list(path), ticks

    def result(self) -> WalkResult:
        images = np.array([hlip_image(p, self.lam, self.t_ssp) for p in self.pushes]).reshape(-1, 4)
        return WalkResult(
            self.plant.outcome or "ok",
            float(self.plant.data.time),
            list(self.controller.events),
            list(self.pushes),
            images,
            np.array(self._times),
            np.array(self._path).reshape(-1, 3),
            self.plant.audit,
            self.controller.qp_failures,
            self.wall_seconds,
        )


def run_walk(
    model: mujoco.MjModel,
    spec: WalkSpec,
    rng: np.random.Generator,
    footstep_filter=None,
    on_tick=None,
) -> WalkResult:
    """Walk for ``spec.seconds`` (or ``spec.max_steps`` impacts), pushed once per step (see
    Walker)."""
    walker = Walker(model, spec, rng, footstep_filter, on_tick)
    walker.run_until()
    return walker.result()


def step_residuals(result: WalkResult, config: hlip.HlipConfig, skip: int = 2) -> np.ndarray:
    """Measured minus HLIP-predicted pre-impact ``[c_x, c_y, v_x, v_y]`` for each step after
    ``skip``.

    The prediction is ``A x_j + B u_j + D d_{j+1}``: the exact HLIP map from the measured pre-impact
    state and the footstep actually placed at impact j, plus the HLIP image of the push that acted
    during the next step (zero without pushes).

    Returns:
      (n, 4) residuals in the global frame.
    """
    a, b = hlip.step_matrices(config)
    ev = result.events
    out = []
    for j in range(skip, len(ev) - 1):
        u = ev[j].landed_xy - ev[j].stance_xy
        c, v = ev[j].x_pre[hlip.C], ev[j].x_pre[hlip.V]
        c_next = a[0, 0] * c + a[0, 1] * v + b[0, 0] * u
        v_next = a[1, 0] * c + a[1, 1] * v + b[1, 0] * u
        if j + 1 < len(result.pushes):
            d = result.push_images[j + 1]
            c_next, v_next = c_next + d[:2], v_next + d[2:]
        out.append(
            np.concatenate([ev[j + 1].x_pre[hlip.C] - c_next, ev[j + 1].x_pre[hlip.V] - v_next])
        )
    return np.array(out).reshape(-1, 4)


def mean_velocity(result: WalkResult, fraction: float = 1.0 / 3.0) -> np.ndarray:
    """Mean COM velocity (2,) over the last ``fraction`` of the walk, m/s."""
    t, p = result.com_times, result.com_path
    if len(t) < 2:
        return np.zeros(2)
    first = np.searchsorted(t, t[-1] - fraction * (t[-1] - t[0]))
    span = t[-1] - t[first]
    return (p[-1, :2] - p[first, :2]) / span if span > 0 else np.zeros(2)
