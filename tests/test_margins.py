"""Failure points by bisection (quadsmc.studies.margins)."""

import math

import numpy as np
import pytest

from quadsmc.studies import margins as limits
from quadsmc.studies.benchmark import FAIL_BOUND, load_task


@pytest.mark.parametrize("threshold", [0.0, 0.3, 0.777, 2.0])
def test_bisection_brackets_a_monotone_threshold(monkeypatch, threshold):
    """With a failure set [threshold, ∞) the bracket holds the threshold and halves per step."""
    monkeypatch.setattr(limits, "fails", lambda sc, c, s, b: limits_value(sc) >= threshold)
    base = load_task("payload", "quadsmc", quick=True)
    r = limits.failure_point(base, "pid", "motor_loss", seeds=1, bound=FAIL_BOUND, iterations=5,
                             duration=1.0)
    if threshold == 0.0:
        assert r["failure_point"] == 0.0
    elif threshold > 0.95:
        assert math.isnan(r["failure_point"]) and r["survived"] == 0.95
    else:
        assert r["survived"] < threshold <= r["failure_point"]
        assert r["failure_point"] - r["survived"] == pytest.approx(0.95 / 2**5)


def limits_value(sc):
    return sc.faults.motor_loss[0]


@pytest.mark.parametrize("kind, x, check", [
    ("wind", 3.0, lambda sc: sc.disturbance.wind == "dryden:3,0,0,1.5,1.5,1.5,1"),
    ("force", 3.0, lambda sc: sc.faults.force == [3.0, 0.0, 0.0]),
    ("torque", 0.2, lambda sc: sc.faults.torque == [0.2, 0.0, 0.0]),
    ("motor_loss", 0.4, lambda sc: sc.faults.motor_loss == [0.4, 0, 0, 0]),
    ("payload", 3.0, lambda sc: sc.faults.payload == 3.0 and sc.faults.payload_t == 1.0),
    ("param", 0.75, lambda sc: sc.uncertainty.delta == 0.75 and sc.uncertainty.mode == "uniform"),
    ("delay", 0.003, lambda sc: sc.delay_steps() == 3),
])
def test_each_kind_sets_its_field(kind, x, check):
    sc = limits.limit_scenario(load_task("payload", "quadsmc"), kind, x, 5.0)
    assert check(sc)
    assert kind == "payload" or sc.faults.payload == 0.0   # the base task's own fault cleared


def test_unknown_kind_is_named():
    with pytest.raises(ValueError, match="kind = 'gale'"):
        limits.limit_scenario(load_task("payload", "quadsmc"), "gale", 1.0, 1.0)


def test_pid_falls_at_the_thrust_ceiling():
    """Rotors up to 2.5 × hover speed give T/W = 6.25: a payload Δm beyond ~5.25 cannot be
    held (± the 20 % draws of m and K_p), and well below it is."""
    base = load_task("payload", "quadsmc")
    assert not limits.fails(limits.limit_scenario(base, "payload", 3.0, 4.0), "pid", 3, FAIL_BOUND)
    assert limits.fails(limits.limit_scenario(base, "payload", 9.0, 4.0), "pid", 3, FAIL_BOUND)



def _roll_delay_margin(kp, ki, kd, tau_m, T):
    """Closed-form delay margin of a PID roll loop on the feedback-linearised double
    integrator: L(s) = (kd s² + kp s + ki) / (s³ (τ_m s + 1)) · e^(−sT/2) (the motor lag, half
    a control period of zero-order hold); margin = phase margin / crossover frequency."""
    w = np.logspace(0, 3, 200001)
    s = 1j * w
    L = (kd * s**2 + kp * s + ki) / (s**3 * (tau_m * s + 1)) * np.exp(-s * T / 2)
    i = np.argmin(np.abs(np.abs(L) - 1))
    return (np.pi + np.angle(L[i])) / w[i]


def test_pid_delay_verdict_brackets_the_roll_loops_closed_form_margin():
    """pid's attitude loop has a triple pole at −ω; with the 20 ms motor lag its roll loop's
    delay margin is about 12 ms in closed form. A delay well inside it is survived and one well
    beyond it is not: from the limits' start offset the roll mode is excited (a hover from
    rest at the reference would leave it to grow from rounding alone, and survive)."""
    from quadsmc.simulation.loop import build_controller

    base = load_task("payload", "quadsmc")
    att = build_controller(base, "pid").attitude
    T = base.simulation.dt * base.simulation.control_every
    margin = _roll_delay_margin(att.kp[1], att.ki[1], att.kd[1], base.vehicle.tau_m, T)
    assert 0.008 < margin < 0.016
    assert not limits.fails(limits.limit_scenario(base, "delay", 0.7 * margin, 5.0), "pid", 3,
                            FAIL_BOUND)
    assert limits.fails(limits.limit_scenario(base, "delay", 1.4 * margin, 5.0), "pid", 3,
                        FAIL_BOUND)

def test_on_rotorpy_pid_falls_at_the_hummingbirds_thrust_ceiling():
    """The limits fly RotorPy's plant when the base does: the hummingbird's rotors (k_eta
    5.57e-6 N s², up to 1500 rad/s, 0.5 kg) give T/W = 4·k_eta·1500²/(m g) = 10.2, so Δm = 3
    is held and Δm = 20 cannot be (± the 20 % draws of m)."""
    pytest.importorskip("rotorpy")
    base = load_task("payload", "hummingbird")
    assert base.rotorpy.fly and base.rotorpy.vehicle == "hummingbird"
    assert not limits.fails(limits.limit_scenario(base, "payload", 3.0, 3.0), "pid", 1, FAIL_BOUND)
    assert limits.fails(limits.limit_scenario(base, "payload", 20.0, 3.0), "pid", 1, FAIL_BOUND)


def test_the_limits_table_names_the_plant(tmp_path):
    """write_limits with two plants: one row per (plant, controller), the delay margin per plant."""
    import pandas as pd

    from quadsmc.report.leaderboard import write_limits

    rows = [dict(plant=p, controller="pid", kind=k, unit=limits.KINDS[k][0], failure_point=f,
                 survived=s, bracket_high=h, evaluations=3)
            for p, f, s, h in (("quadsmc", 0.125, 0.1, 0.125), ("hummingbird", math.nan, 0.2, 0.2))
            for k in ("delay",)]
    write_limits(pd.DataFrame(rows), tmp_path, bound=FAIL_BOUND, seeds=2)
    md = (tmp_path / "limits.md").read_text()
    assert "| quadsmc | pid | 0.125 |" in md and "| hummingbird | pid | >0.2 |" in md
    assert "pid on quadsmc 0.1" in md and "pid on hummingbird 0.2" in md
