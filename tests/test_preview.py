"""The MPCs preview the scenario's reference over their horizon (SPEC §15.4).

Truths: the circle's closed form cos ωt, sin ωt and its derivatives at t_k + j·h; a step
reference that the extrapolation cannot see before it happens; a parabola, which the
constant-acceleration extrapolation reproduces exactly.
"""

import numpy as np
import pytest

from quadsmc import load_scenario, simulate, simulate_scenarios
from quadsmc.controllers import Track, make_controller
from quadsmc.controllers.mpc_pos import MPCPosition
from quadsmc.controllers.preview import preview_track
from quadsmc.simulation.compiled import ENV_COMPILED
from quadsmc.simulation.loop import build_controller

from compiled_cases import _assert_identical, _sc

H, NODES = 0.05, 20   # SPEC §15.4: 1 s in 20 intervals
W = 2 * np.pi * 0.25  # the circle scenario: x = cos(ωt), y = sin(ωt), z = 1


def _circle(tau):
    """r, ṙ, r̈ of [x, y] at the times ``tau``, closed form."""
    c, s = np.cos(W * tau), np.sin(W * tau)
    return (np.stack([c, s], -1), np.stack([-W * s, W * c], -1),
            np.stack([-W * W * c, -W * W * s], -1))


def _vehicle_track(xy: Track) -> Track:
    """[x, y] with z = 1 and ψ = 0 held: the four channels of a whole-vehicle law."""
    n = xy.r.shape[0]
    return Track(*(np.column_stack([a, np.full(n, z0), np.zeros(n)])
                   for a, z0 in zip(xy, (1.0, 0.0, 0.0))))


def _spy_position(ctrl, seen):
    """Record the position half's preview window after each of its steps (replacing the
    method on the instance keeps the run on the Python loop)."""
    pos = ctrl.position
    real = type(pos).step

    def step(t, x, ref, u1, state):
        out = real(pos, t, x, ref, u1, state)
        seen.append((t, state.window.copy()))
        return out
    pos.step = step


def test_mpc_pos_is_handed_the_scenarios_reference_at_the_node_times():
    """Also past the run's end: the scenario's reference is sampled a horizon beyond it."""
    sc = _sc("circle", 1.2)
    ctrl = build_controller(sc, "mpc-pos+indi")
    seen = []
    _spy_position(ctrl, seen)
    simulate(sc, ctrl)
    assert len(seen) == 600   # every control step of 2 ms
    for t, win in seen[::23] + seen[-1:]:
        r, dr, ddr = _circle(t + H * np.arange(NODES + 1))
        np.testing.assert_allclose(win[0, 0], r, atol=1e-12)
        np.testing.assert_allclose(win[0, 1], dr, atol=1e-12)
        np.testing.assert_allclose(win[0, 2], ddr, atol=1e-12)


def test_mpc_is_handed_the_scenarios_reference_at_the_node_times(monkeypatch):
    sc = _sc("circle", 1.1, simulation={"control_every": 10})   # 100 Hz: a solve per step
    ctrl = build_controller(sc, "mpc")
    refs = []
    real = ctrl.solver.solve
    monkeypatch.setattr(ctrl.solver, "solve",
                        lambda x0, U, Xref, Uref, p: refs.append(Xref.copy()) or
                        real(x0, U, Xref, Uref, p))
    simulate(sc, ctrl)
    assert len(refs) == 110
    for k, X in enumerate(refs[:11]):
        tau = 0.01 * k + H * np.arange(1, NODES + 1)   # x_1 … x_N: the node ends
        r, dr, _ = _circle(tau)
        np.testing.assert_allclose(X[0, :, 0:2], r, atol=1e-12)
        np.testing.assert_allclose(X[0, :, 6:8], dr, atol=1e-12)
        np.testing.assert_allclose(X[0, :, 2], 1.0, atol=0)
        np.testing.assert_allclose(X[0, :, 8], 0.0, atol=0)


def _step_ahead(at=1.0, x="1"):
    """Hover at the origin (z = 1), a step of x to ``x`` m at ``at`` s."""
    return _sc("hover", at, reference={"x": f"{x}*step(t - {at})", "y": "0", "z": "1",
                                       "psi": "0"},
               initial={"state": [0, 0, 1] + [0] * 9})


@pytest.mark.parametrize("name", ["mpc-pos+indi", "mpc"])
def test_the_previewing_mpc_moves_before_a_step_the_extrapolating_one_cannot_see(name):
    sc = _step_ahead()
    previewing = simulate(sc, name)
    blind = build_controller(sc, name)
    for part in (blind, getattr(blind, "position", None)):
        if part is not None:
            part.set_reference = lambda times, track: None   # a law without the hook
    extrapolating = simulate(sc, blind)
    x_p, x_e = previewing.x[0, :, 0], extrapolating.x[0, :, 0]
    t = previewing.t
    # before the step enters the horizon (t < 1 − 1 s = 0): nothing to see, both at rest
    assert np.all(np.abs(x_e) < 1e-9), "the extrapolation saw the step"
    # the previewing law starts towards the step within the horizon and is under way at 1 s
    assert x_p[-1] > 0.05
    assert np.all(np.diff(x_p[t > 0.5]) >= -1e-12)


def test_per_member_references_each_previewed_compiled_as_python(monkeypatch):
    scs = [_step_ahead(1.0, "1"), _step_ahead(1.0, "-0.5")]
    out = {}
    for mode in ("1", "0"):
        monkeypatch.setenv(ENV_COMPILED, mode)
        out[mode] = simulate_scenarios(scs, "mpc-pos+indi", log_signals=True)
    for a, b in zip(out["1"], out["0"]):
        _assert_identical(a, b)
    up, down = (r.x[0, -1, 0] for r in out["1"])
    assert up > 0.05 and down < -0.025   # each member towards its own step


def test_per_member_windows_are_each_members_reference():
    sc = load_scenario("circle")
    ctrl = MPCPosition(sc.nominal_params(), 0.01)
    t = np.arange(301) * 0.01
    r, dr, ddr = _circle(t)
    # member 1 flies the circle shifted by a quarter period and by 2 m in x
    r1, dr1, ddr1 = _circle(t + 1.0)
    track = Track(np.stack([r, r1 + [2.0, 0.0]], 1), np.stack([dr, dr1], 1),
                  np.stack([ddr, ddr1], 1))
    ctrl.set_reference(t, track)
    st = ctrl.init(2)
    k = 40
    now = Track(track.r[k], track.dr[k], track.ddr[k])
    ctrl.step(t[k], np.zeros((2, 12)), now, np.full(2, 9.81), st)
    tau = t[k] + H * np.arange(NODES + 1)
    np.testing.assert_allclose(st.window[0, 0], _circle(tau)[0], atol=1e-12)
    np.testing.assert_allclose(st.window[1, 0], _circle(tau + 1.0)[0] + [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(st.window[1, 2], _circle(tau + 1.0)[2], atol=1e-12)
    with pytest.raises(ValueError, match=r"reference track for 2 members .*expected 1 or the "
                                         r"batch, 3"):
        ctrl.step(t[k], np.zeros((3, 12)), now, np.full(3, 9.81), ctrl.init(3))


def test_beyond_the_end_the_last_sample_is_held():
    p = load_scenario("circle").nominal_params()
    t = np.arange(101) * 0.01   # a 1 s run
    r, dr, ddr = _circle(t)
    pos = MPCPosition(p, 0.01)
    pos.set_reference(t, Track(r, dr, ddr))
    st = pos.init(1)
    k = 80   # t = 0.8 s: nodes j ≥ 4 fall beyond the end
    pos.step(t[k], np.zeros((1, 12)), Track(r[k][None], dr[k][None], ddr[k][None]),
             np.array([9.81]), st)
    inside = _circle(t[k] + H * np.arange(5))
    for i in range(3):
        np.testing.assert_allclose(st.window[0, i, :5], inside[i], atol=1e-12)
        np.testing.assert_array_equal(st.window[0, i, 4:], np.broadcast_to(
            (r, dr, ddr)[i][-1], (NODES - 3, 2)))
    mpc = make_controller("mpc", p, 0.01)
    full = _vehicle_track(Track(r, dr, ddr))
    mpc.set_reference(t, full)
    wr, wdr, wddr = mpc.window(t[k], None, 1)
    np.testing.assert_array_equal(wr[0, 4:], np.broadcast_to(full.r[-1], (NODES - 3, 4)))
    np.testing.assert_array_equal(wddr[0, 4:], np.broadcast_to(full.ddr[-1], (NODES - 3, 4)))


def test_between_grid_times_the_preview_interpolates_linearly():
    """A node step that is not a whole number of grid steps (0.05 s on a 0.03 s grid)."""
    p = load_scenario("circle").nominal_params()
    t = np.arange(101) * 0.03
    r, dr, ddr = _circle(t)
    pos = MPCPosition(p, 0.03)
    pos.set_reference(t, Track(r, dr, ddr))
    st = pos.init(1)
    pos.step(t[10], np.zeros((1, 12)), Track(r[10][None], dr[10][None], ddr[10][None]),
             np.array([9.81]), st)
    s = t[10] + H * np.arange(NODES + 1)
    expected = np.stack([np.interp(s, t, r[:, i]) for i in range(2)], -1)
    np.testing.assert_allclose(st.window[0, 0], expected, atol=1e-12)
    # and the closed form to the interpolation's error, step²·ω²/8
    np.testing.assert_allclose(st.window[0, 0], _circle(s)[0], atol=0.03 ** 2 * W ** 2 / 8)


def test_without_the_hook_the_extrapolation_is_the_preview_of_a_parabola():
    """r = r0 + v t + a t²/2 is its own constant-acceleration extrapolation: the law built
    by hand and stepped without ``set_reference`` commands what the previewing one does."""
    p = load_scenario("circle").nominal_params()
    t = np.arange(301) * 0.01
    a, v, r0 = np.array([0.4, -0.3]), np.array([0.2, 0.5]), np.array([0.1, -0.2])
    par = Track(r0 + v * t[:, None] + 0.5 * a * t[:, None] ** 2, v + a * t[:, None],
                np.broadcast_to(a, (301, 2)).copy())
    x = np.zeros((1, 12))
    x[0, 6] = 0.1
    cmds = []
    for hooked in (True, False):
        pos = MPCPosition(p, 0.01)
        if hooked:
            pos.set_reference(t, par)
        st = pos.init(1)
        k = 20
        u, _ = pos.step(t[k], x, Track(*(f[k][None] for f in par)), np.array([9.81]), st)
        cmds.append(u)
    np.testing.assert_allclose(cmds[0], cmds[1], rtol=1e-9, atol=1e-12)
    mpc = make_controller("mpc", p, 0.01)
    full = _vehicle_track(par)
    now = Track(*(f[20][None] for f in full))
    before = mpc.window(t[20], now, 1)
    mpc.set_reference(t, full)
    after = mpc.window(t[20], now, 1)
    for b, c in zip(before, after):
        np.testing.assert_allclose(b, c, rtol=1e-12, atol=1e-12)


def test_simulate_drops_the_reference_after_the_run():
    sc = _sc("circle", 0.05)
    ctrl = build_controller(sc, "mpc-pos+indi")
    simulate(sc, ctrl)
    st = ctrl.position.init(1)
    now = Track(np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    ctrl.position.step(3.0, np.zeros((1, 12)), now, np.array([9.81]), st)
    assert not st.window.any()   # no track: the extrapolation, the window untouched


@pytest.mark.parametrize("times, track, match", [
    (np.array([0.0, 0.01, 0.03]), Track(*np.zeros((3, 3, 2))),
     r"set_reference: times from 0 to 0.03 s with steps 0.01 to 0.02 s; expected a uniform"),
    (np.arange(11) * 0.003, Track(*np.zeros((3, 11, 2))),
     r"times with step 0.003 s; expected the law's control step 0.01 s to be a whole number"),
    (np.arange(11) * 0.01, Track(*np.zeros((3, 12, 2))),
     r"track.r of shape \(12, 2\); expected \(11, 2\) or \(11, B, 2\)"),
    (np.arange(11) * 0.01, Track(*np.zeros((3, 11, 4))),
     r"track.r of shape \(11, 4\); expected \(11, 2\)"),
    (np.arange(11) * 0.01, None, r"times and track go together"),
    (np.array([0.0]), Track(*np.zeros((3, 1, 2))), r"times of shape \(1,\); expected at least"),
])
def test_bad_preview_input_is_named(times, track, match):
    pos = MPCPosition(load_scenario("circle").nominal_params(), 0.01)
    with pytest.raises(ValueError, match=match):
        pos.set_reference(times, track)


def test_a_nonfinite_track_is_named():
    with pytest.raises(ValueError, match=r"controller 'mpc': set_reference: track.ddr has "
                                         r"non-finite values"):
        preview_track(np.arange(3) * 0.01, Track(np.zeros((3, 4)), np.zeros((3, 4)),
                                                 np.full((3, 4), np.nan)),
                      channels=4, step=0.01, name="mpc")
