"""hal-sim's simulated servo against MuJoCo: OP3 step responses, unloaded and gravity-loaded.

Run with `.venv/bin/python -m pytest -s tests/test_servo_step.py` from hil-sim/ to see the
tables (the binary is built into `$CARGO_TARGET_DIR`, else the workspace's `target/`). See
servo/step_response.py for how the parameters are derived.

Tolerances (brief: rise, overshoot and steady-state error within 10 %, RMS below 3 % of the step):
* rise time and overshoot: within 10 % of MuJoCo's value;
* steady-state error: within 10 % of MuJoCo's, or within a floor where MuJoCo's is close to zero
  (inside the friction dead band ±frictionloss/kp = ±1.42 mrad the final position is set by the
  friction model's behaviour at rest, not by the dynamics):
  - MuJoCo's soft friction model (hal-sim's default): 5 % of the dead band (0.07 mrad);
  - hard Coulomb friction: the dead band itself, since a Coulomb joint sticks where MuJoCo's
    soft friction keeps creeping towards equilibrium;
* RMS of the position difference over 1 s: below 3 % of the step.
"""

import pytest

from conftest import cargo_bin
from servo import step_response as sr

FRICTION_FLOOR = {"mujoco_soft": 0.05, "coulomb": 1.0}  # × frictionloss / kp


@pytest.fixture(scope="session")
def step_bin(shared_models):
    return cargo_bin("aplomb-hal-sim-step", "aplomb-hal-sim")


def test_mujoco_reproduces_the_reference_knee_step(shared_models):
    """Our MuJoCo set-up gives the brief's reference for l_knee 0 → 0.5 rad at 1 ms."""
    model = sr.load_welded()
    t, q, tau = sr.mujoco_step(model, "l_knee", 0.5)
    m = sr.metrics(t, q, tau, 0.5, 5.0)
    assert m.rise == pytest.approx(0.114, rel=0.02)
    assert m.overshoot == pytest.approx(8.3, rel=0.02)
    assert m.sse == pytest.approx(8.5e-3, rel=0.02)
    assert m.saturated == pytest.approx(0.098, rel=0.02)


def test_gravity_of_a_hinge_subtree_is_exactly_a_sine_cosine(shared_models):
    model = sr.load_welded()
    for joint in sr.JOINTS:
        load = sr.joint_load(model, joint)
        assert load.fit_residual < 1e-9, f"{joint}: fit residual {load.fit_residual} N·m"
    assert sr.joint_load(model, "head_pan").gravity_sin == pytest.approx(0.0, abs=1e-12)
    assert abs(sr.joint_load(model, "l_hip_pitch").gravity_sin) > 0.5  # a real load


@pytest.mark.parametrize("friction", ["mujoco_soft", "coulomb"])
def test_hal_sim_step_responses_match_mujoco(step_bin, friction):
    cases = sr.run_cases(step_bin, friction)
    print()
    print(sr.table(cases, friction))
    failures = []
    for c in cases:
        m, s, name = c.mujoco, c.sim, f"{c.joint} 0→{c.target:g}"
        floor = FRICTION_FLOOR[friction] * c.load.servo["frictionloss"] / c.load.servo["kp"]
        if abs(s.rise - m.rise) > 0.10 * m.rise:
            failures.append(f"{name}: rise {s.rise * 1e3:.1f} ms vs MuJoCo {m.rise * 1e3:.1f} ms")
        if abs(s.overshoot - m.overshoot) > 0.10 * abs(m.overshoot):
            failures.append(f"{name}: overshoot {s.overshoot:.2f} % vs MuJoCo {m.overshoot:.2f} %")
        if abs(s.sse - m.sse) > max(0.10 * abs(m.sse), floor):
            failures.append(f"{name}: sse {s.sse * 1e3:.3f} mrad vs MuJoCo {m.sse * 1e3:.3f} mrad")
        if c.rms_percent >= 3.0:
            failures.append(f"{name}: RMS difference {c.rms_percent:.2f} % of the step")
    assert not failures, "\n".join(failures)
