"""Ground truth for the full-body walk: it stands pushes, is deterministic, and gets no help from
outside.

* a short pushed walk (dmax 0.1 m/s, seed 7, checked once) does not fall;
* the same seed gives the bitwise-identical trajectory and events, another seed a different one;
* a diverging simulation ends as "diverged" through ``Plant.step``, never as an exception;
* "no help from outside": the ctrl and xfrc_applied recorded at every physics step, replayed with
  plain ``mj_step`` on a fresh MjData from the same keyframe, reproduce the final qpos bitwise (so
  nothing else acted: no qpos/qvel writes, no helper forces); the audited push impulse is sum(m dv);
  actuator forces stay inside ctrlrange; xfrc_applied is zero outside the pushes; the robot model
  has no equality constraints or mocap bodies;
* undisturbed walking in place meets the HLIP-fidelity goals (regression test against the exact
  HLIP);
* snapshot/restore reruns the same ticks (see the tolerances below);
* with re-timed steps (dmax 0.3) every push still acts whole and pushes never overlap;
* a re-timed swing keeps its path continuous.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from controllers.robot import RobotModel
from controllers.swing import SwingClock
from controllers.walking import WalkConfig
from models import load_biped
from testbed.sim.plant import Plant, PlantConfig
from testbed.sim.pushes import push_force
from testbed.sim.walk import Walker, WalkSpec, step_residuals

PUSH_SEED = 7  # checked once: 4 s at dmax 0.1 walks 10 steps with 11 pushes, no fall
# The replay below records two physics steps per control tick, so it fixes the plant at two
# substeps.
PUSH_SPEC = WalkSpec(seconds=4.0, dmax=0.1, plant=PlantConfig(substeps=2))


class _Recorder:
    """Wraps the controller: logs what it returns and the push force at the tick's first physics
    step.

    Every other attribute is the controller's own, so the Walker runs exactly as without the
    wrapper.
    """

    def __init__(self, inner, log):
        self.__dict__.update(_inner=inner, _log=log)

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __call__(self, data):
        tau = self._inner(data)
        self._log.append((np.array(tau, dtype=float), data.xfrc_applied.copy(), data.qpos.copy()))
        return tau


def _recorded_walk(model, seed):
    """A pushed walk with ctrl and xfrc_applied of every physics step (Plant's substeps = 2).

    The controller runs in the first substep (after the push of that substep is applied);
    ``on_tick`` sees the state after the second substep, whose xfrc_applied was set before it and
    left alone.
    """
    calls, ticks = [], []
    walker = Walker(
        model,
        PUSH_SPEC,
        np.random.default_rng(seed),
        on_tick=lambda d, c: ticks.append((d.ctrl.copy(), d.xfrc_applied.copy())),
    )
    assert walker.plant.config.substeps == 2
    walker.controller = _Recorder(walker.controller, calls)
    walker.run_until()
    assert len(calls) == len(ticks)
    steps = []  # (ctrl, xfrc) per physics step
    for (tau, xfrc0, _), (ctrl_after, xfrc1) in zip(calls, ticks):
        steps.append((tau, xfrc0))
        steps.append((ctrl_after, xfrc1))
    return walker, walker.result(), steps, calls


@pytest.fixture(scope="module")
def model():
    return load_biped()


@pytest.fixture(scope="module")
def pushed(model):
    return _recorded_walk(model, PUSH_SEED)


def test_robot_model_has_no_constraints_or_mocap(model):
    assert model.neq == 0  # no equality constraints (welds, connects) holding the robot
    assert model.nmocap == 0
    assert (
        model.njnt == 13 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    )  # free base + 12 joints


def test_pushed_walk_does_not_fall(pushed):
    _, result, _, _ = pushed
    assert result.outcome == "ok"
    assert result.seconds_walked == pytest.approx(PUSH_SPEC.seconds, abs=0.01)
    assert len(result.events) >= 10 and len(result.pushes) >= 10
    assert result.qp_failures == 0
    assert max(np.linalg.norm(p.dv) for p in result.pushes) > 0.05  # the pushes were real


def test_replay_with_plain_mj_step_is_bitwise(model, pushed):
    walker, _, steps, calls = pushed
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_forward(model, data)  # as Plant.reset
    for i, (ctrl, xfrc) in enumerate(steps):
        if i % 2 == 0:  # the controller saw exactly this state
            assert np.array_equal(data.qpos, calls[i // 2][2]), (
                f"state differs before tick {i // 2}"
            )
        data.ctrl[:] = ctrl
        data.xfrc_applied[:] = xfrc
        mujoco.mj_step(model, data)
    assert np.array_equal(data.qpos, walker.plant.data.qpos)
    assert np.array_equal(data.qvel, walker.plant.data.qvel)


def test_ctrl_is_held_across_substeps(pushed):
    _, _, steps, _ = pushed
    for i in range(0, len(steps), 2):
        assert np.array_equal(steps[i][0], steps[i + 1][0])


def test_push_impulse_and_forces(model, pushed):
    walker, result, steps, _ = pushed
    mass = walker.controller.robot.mass
    assert mass == pytest.approx(float(model.body_subtreemass[model.body("pelvis").id]))
    expected = sum(mass * np.append(p.dv, 0.0) for p in result.pushes)
    np.testing.assert_allclose(result.audit.push_impulse, expected, rtol=0, atol=1e-12)
    assert result.audit.push_force_time == pytest.approx(
        sum(p.duration for p in result.pushes), abs=1e-9
    )
    torso = model.body("torso").id
    xfrc = np.array([x for _, x in steps])  # (n, nbody, 6)
    others = np.delete(xfrc, torso, axis=1)
    assert not others.any() and not xfrc[:, torso, 3:].any()  # only a force, only on the torso
    forces = {tuple(push_force(p, mass)) for p in result.pushes}
    on = np.flatnonzero(np.abs(xfrc[:, torso, :3]).sum(axis=1) > 0)
    assert all(
        tuple(xfrc[i, torso, :3]) in forces for i in on
    )  # each push's exact force, nothing else
    dt = model.opt.timestep
    assert len(on) == int(round(sum(p.duration for p in result.pushes) / dt))
    assert (
        not xfrc[on[-1] + 1 :].any() and not walker.plant.data.xfrc_applied.any()
    )  # zero after the last


def test_actuator_forces_within_ctrlrange(model, pushed):
    _, result, steps, _ = pushed
    assert 0 < result.audit.max_ctrl_ratio <= 1.0
    limit = np.abs(model.actuator_ctrlrange).max(axis=1)
    assert all(np.all(np.abs(ctrl) <= limit + 1e-12) for ctrl, _ in steps)
    assert np.all(model.actuator_ctrllimited)


def test_same_seed_same_trajectory_other_seed_differs(model, pushed):
    walker, result, _, _ = pushed
    again = Walker(model, PUSH_SPEC, np.random.default_rng(PUSH_SEED))
    again.run_until()
    res = again.result()
    assert np.array_equal(again.plant.data.qpos, walker.plant.data.qpos)
    assert len(res.events) == len(result.events)
    for a, b in zip(res.events, result.events):
        for fa, fb in zip(a, b):
            assert np.array_equal(fa, fb)
    assert np.array_equal(res.com_path, result.com_path)

    other = Walker(model, PUSH_SPEC, np.random.default_rng(PUSH_SEED + 1))
    other.run_until()
    assert not np.array_equal(other.result().push_images, result.push_images)
    assert not np.array_equal(other.plant.data.qpos, walker.plant.data.qpos)


def _run_plant(model, controller, ticks=300):
    plant = Plant(model)
    n = 0
    while plant.step(controller) and n < ticks:
        n += 1
    return plant, n


@pytest.mark.parametrize("timestep", [10.0, 1e3])  # huge velocities; MuJoCo's bad-QACC reset
def test_crazy_timestep_is_diverged_not_an_exception(timestep):
    model = load_biped()
    model.opt.timestep = timestep
    plant, _ = _run_plant(model, lambda d: np.zeros(model.nu))
    assert plant.outcome == "diverged"
    assert not plant.step(lambda d: np.zeros(model.nu))  # an ended trial stays ended
    assert not plant.data.xfrc_applied.any()


def test_nan_torques_are_diverged(model):
    # MuJoCo would replace a NaN ctrl by zero (mjWARN_BADCTRL) and the robot would merely collapse;
    # the plant reports the controller's non-finite output as a divergence at once.
    plant, _ = _run_plant(model, lambda d: np.full(model.nu, np.nan))
    assert plant.outcome == "diverged"


def test_nan_torques_never_raise(model):
    plant, n = _run_plant(model, lambda d: np.full(model.nu, np.nan))
    assert plant.outcome == "diverged" and n == 0  # ended at the first tick


@pytest.mark.slow
def test_in_place_walk_matches_exact_hlip(model):
    spec = WalkSpec(seconds=10.0)
    walker = Walker(model, spec, np.random.default_rng(0))
    walker.run_until()
    result = walker.result()
    assert result.outcome == "ok"
    res = step_residuals(result, spec.walk.gait.hlip)
    assert len(res) >= 20
    rms = np.sqrt(np.mean(res**2, axis=0))  # c_x, c_y, v_x, v_y
    assert np.all(rms[:2] < 0.01), rms
    assert np.all(rms[2:] < 0.05), rms


def _branch(model, dmax):
    walker = Walker(model, WalkSpec(seconds=6.0, dmax=dmax), np.random.default_rng(3))
    walker.run_until(4)
    snap, rng_state = walker.snapshot(), copy.deepcopy(walker.rng.bit_generator.state)
    walker.run_until(8)
    first = (
        walker.plant.data.qpos.copy(),
        [e.time for e in walker.controller.events],
        list(walker.pushes),
    )
    walker.restore(snap)
    walker.rng.bit_generator.state = rng_state
    walker.run_until(8)
    second = (
        walker.plant.data.qpos.copy(),
        [e.time for e in walker.controller.events],
        list(walker.pushes),
    )
    return first, second


@pytest.mark.slow
@pytest.mark.parametrize("dmax", [0.0, 0.1])
def test_snapshot_restore_reruns_the_same_ticks(model, dmax):
    """Measured here: 7e-11 (undisturbed) and 9e-6 (pushed) in qpos after 4 steps, not bitwise: the
    OSQP solvers' adapted rho and ADMM iterate z are not part of the snapshot (see the bitwise
    test)."""
    (q1, ev1, p1), (q2, ev2, p2) = _branch(model, dmax)
    assert ev1 == ev2  # same impact times, to the tick
    assert len(p1) == len(p2) and all(np.array_equal(a.dv, b.dv) for a, b in zip(p1, p2))
    np.testing.assert_allclose(q2, q1, rtol=0, atol=1e-4)


@pytest.mark.slow
def test_snapshot_restore_repeats_to_solver_precision(model):
    # The controller, the plant (mj_getState/mj_setState) and each OSQP problem's (x, y, rho) are
    # restored; OSQP's one-pass data scaling depends on the update history, so a restored branch
    # agrees to ~1e-10 rather than bit for bit (scaling=0 would be bitwise but fails to converge on
    # some ticks).
    (q1, _, _), (q2, _, _) = _branch(model, 0.1)
    np.testing.assert_allclose(q1, q2, rtol=0, atol=1e-8)


def test_retimed_swing_phase_is_continuous_and_lands_at_the_new_time(model):
    """Timing adaptation changes the planned duration mid-swing: the swing phase (hence the swing
    path) stays continuous, reaches 1 at the new touchdown time, and the reference velocity scales
    with it."""
    cfg = WalkConfig()
    t_ssp = cfg.gait.hlip.t_ssp
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_forward(model, data)
    start = RobotModel(model).foot_pose(data, "l")[0]  # the first swing foot at lift-off
    target = start + np.array([0.05, -0.2, 0.0])
    clock = SwingClock(t_ssp)  # as the walking controller starts each step
    assert clock.phase(0.1) == pytest.approx(0.1 / t_ssp)

    def ref_at(t_in):
        args = (cfg.swing_height, cfg.touchdown_speed, cfg.late_speed)
        return clock.reference(start, target, t_in, *args)

    before = ref_at(0.1)
    clock.set_duration(0.1, 0.2)
    after = ref_at(0.1)
    assert clock.phase(0.1) == pytest.approx(0.1 / t_ssp)
    assert clock.phase(0.2) == pytest.approx(1.0)
    # Horizontal path continuous; the height moves by the touchdown-speed term's rescaling (< 2 mm).
    (pos0, vel0, _), (pos1, vel1, _) = before, after  # rows [pos; vel; acc]
    np.testing.assert_allclose(pos1[:2], pos0[:2], atol=1e-12)
    assert abs(pos1[2] - pos0[2]) < 2e-3
    # The remaining path is covered faster: horizontal velocity scales by the phase-rate ratio.
    rate = (1.0 - 0.1 / t_ssp) / (0.2 - 0.1) * t_ssp
    np.testing.assert_allclose(vel1[:2], rate * vel0[:2], rtol=1e-9)
    np.testing.assert_allclose(ref_at(0.2)[0, :2], target[:2], atol=1e-12)


def test_every_push_is_applied_whole_when_steps_are_retimed(model):
    """At dmax 0.3 steps get shortened, and a push can outlast its step: it still acts whole, the
    next one waits for it (no overlap), and the audited impulse is exactly sum(m dv) (seed 0: 6
    re-timed steps, one push crossing an impact; before the push queue, 1.44 s of 1.5 s of push
    force were applied)."""
    walker = Walker(model, WalkSpec(seconds=12.0, dmax=0.3, max_steps=30), np.random.default_rng(0))
    walker.run_until()
    result = walker.result()
    assert result.outcome == "ok"
    ev = result.events
    assert sum(e.planned_duration < walker.t_ssp - 1e-9 for e in ev) > 0
    step_start = [walker.controller.config.startup_time] + [e.time for e in ev]
    windows = [
        (step_start[j] + p.start, step_start[j] + p.start + p.duration)
        for j, p in enumerate(result.pushes)
    ]
    assert all(b[0] >= a[1] - 1e-12 for a, b in zip(windows, windows[1:]))
    assert any(w[1] > e.time for w, e in zip(windows, ev))  # a push outlasted its (shortened) step
    dt = model.opt.timestep
    finished = [p for p, w in zip(result.pushes, windows) if w[1] <= walker.plant.data.time + 1e-9]
    mass = walker.controller.robot.mass
    np.testing.assert_allclose(
        result.audit.push_impulse,
        sum(mass * np.append(p.dv, 0.0) for p in finished),
        rtol=0,
        atol=1e-9,
    )
    assert result.audit.push_force_time == pytest.approx(
        len(finished) * dt * round(0.05 / dt), abs=1e-9
    )


def test_contact_check_agrees_with_mujocos_contact_list_through_a_walk():
    """RobotModel.in_contact (a loop over the raw contact arrays) against the per-contact objects: a
    corner geom of that foot in a contact with distance <= 1e-4 m, at every tick of a pushed walk
    with steps."""
    seen = {(side, hit): 0 for side in "lr" for hit in (True, False)}

    def check(data, controller):
        robot = controller.robot
        for side in "lr":
            corners = set(robot.feet[side].corner_geoms)
            expected = any(
                (data.contact[i].geom[0] in corners or data.contact[i].geom[1] in corners)
                and data.contact[i].dist <= 1e-4
                for i in range(data.ncon)
            )
            assert robot.in_contact(data, side) == expected
            seen[(side, expected)] += 1

    Walker(
        load_biped(), WalkSpec(seconds=2.0, dmax=0.1), np.random.default_rng(3), on_tick=check
    ).run_until()
    assert min(seen.values()) > 10, seen  # both feet were seen on and off the ground
