"""The Python glue around RotorPy's plant: the compiled conversions and the batched
winds give the same bits as SciPy and as the glue they replaced.

The reference is the glue as it was before it was compiled (SciPy's ``Rotation.as_euler``,
NumPy's Euler-rate formula, one ``update`` per member and gust in Python floats, the
per-step ``np.stack``), kept here verbatim: a flight through it and through the plant must
agree to the bit (``np.array_equal``) in states, commands and every logged signal. The
applied input is the one exception: the plant's kernel sums ``f_to_TM (k_η ω²)`` in index
order where NumPy's ``@`` calls BLAS (fused multiply–adds), so it agrees to rounding.
"""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.rotorpy
pytest.importorskip("rotorpy")

from scipy.spatial.transform import Rotation

from quadsmc.controllers.base import wrap_angle
from quadsmc.plants import rotorpy as rp
from quadsmc.scenario.wind import DrydenGust, MemberWinds, make_wind, wind_series
from quadsmc.simulation.loop import simulate
from quadsmc.studies.benchmark import load_task


# -- the glue as it was -----------------------------------------------------------------------
def _old_euler(q):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SciPy's gimbal-lock warning
        zyx = Rotation.from_quat(q.reshape(-1, 4)).as_euler("ZYX")
    return zyx[:, ::-1].reshape(q.shape[:-1] + (3,))


def _old_rates(e, w):
    sf, cf, ct = np.sin(e[..., 0]), np.cos(e[..., 0]), np.cos(e[..., 1])
    a = sf * w[..., 1] + cf * w[..., 2]
    return np.stack([w[..., 0] + np.tan(e[..., 1]) * a, cf * w[..., 1] - sf * w[..., 2],
                     a / ct], axis=-1)


def _old_states(s, psi_prev):
    e = _old_euler(s[:, 6:10])
    e[:, 2] = psi_prev + wrap_angle(e[:, 2] - psi_prev)
    return np.concatenate([s[:, 0:3], e, s[:, 3:6], _old_rates(e, s[:, 10:13])], axis=1)


class _OldDryden:
    """RotorPy's Dryden difference equation per axis in Python floats, one draw per call."""

    def __init__(self, gust: DrydenGust):
        self.rng, self.c = gust.rng, gust._c[0].tolist()
        self.mean = gust.mean.tolist()
        self.u, self.y = [[0.0, 0.0] for _ in range(3)], [[0.0, 0.0] for _ in range(3)]

    def update(self, t, position):
        u = self.rng.uniform(-1.0, 1.0, 3).tolist()
        out = []
        for i, (C1, C2, C3, C4, C5, C6) in enumerate(self.c):
            uu, yy = self.u[i], self.y[i]
            y = (C4 * u[i] + C5 * uu[0] + C6 * uu[1] - C2 * yy[0] - C3 * yy[1]) / C1
            uu[1], uu[0] = uu[0], u[i]
            yy[1], yy[0] = yy[0], y
            out.append(self.mean[i] + y)
        return np.array(out)


def _old_step(self, t, i, x, u_cmd, active):
    qp = self.qp
    w2, self.u_allocated, rotor_sat = rp.allocate(
        u_cmd, self._G, self._M, float(qp["rotor_speed_min"]) ** 2,
        float(qp["rotor_speed_max"]) ** 2)
    infeasible = np.any(np.einsum("ij,bj->bi", self._G[0], u_cmd) < 0, axis=1)
    saturated = rotor_sat.any(axis=1)
    w_cmd = np.sqrt(w2)
    S = self.states
    members = np.flatnonzero(active)
    pos = S[:, 0:3].copy()
    if members.size:
        S[members, 13:16] = [self._old_winds[b].update(t, pos[b]) for b in members]
    ok = self._step_rotorpy(t, S, w_cmd, members) if self.engine == "rotorpy" else \
        _old_step_compiled(self, t, S, w_cmd, active)
    fine = active & ok
    if fine.all():
        x_new = _old_states(S, x[:, 5])
    else:
        x_new = x.copy()
        x_new[fine] = _old_states(S[fine], x[fine, 5])
        x_new[active & ~ok] = np.nan
    w_rot = S[:, 16:]
    TM = (qp["k_eta"] * w_rot**2) @ self.f_to_TM.T
    self.signals = {"rotorpy.wind": S[:, 13:16].copy(), "rotorpy.rotor_speeds": w_rot.copy(),
                    "rotor_speed": w_rot.copy(), "rotor_saturated": rotor_sat,
                    "u_alloc": self.u_allocated}
    m = TM[:, 1:]
    u = np.stack([TM[:, 0] * np.ones(m.shape[:-1]), m[..., 0] / self.l, m[..., 1] / self.l,
                  m[..., 2]], axis=-1)
    return x_new, u, infeasible, saturated


def _old_step_compiled(self, t, S, w_cmd, active):
    from quadsmc.plants.rotorpy_engine import BAD_INPUT, step_members

    v, B = self.vehicles, S.shape[0]
    mass, weight, scale, moment = v.mass, v.weight(v.mass), np.ones((B, 4)), np.zeros((B, 3))
    f = self.faults
    if f is not None:
        rows = lambda a: np.ascontiguousarray(a[np.minimum(np.arange(B), a.shape[0] - 1)])
        mass = v.mass * f.mass_factor(t)
        weight = v.weight(mass) + rows(f.force)
        moment = rows(f.torque)
        eff = f.efficiency(t)
        if eff is not None:
            scale = np.ascontiguousarray(np.broadcast_to(np.sqrt(eff), (B, 4)))
    out = np.empty_like(S)
    status = np.zeros(B, np.int8)
    step_members(S, np.ascontiguousarray(w_cmd), v.coef, mass, weight, v.inertia,
                 v.inv_inertia, v.rotor_pos, v.rotor_dir, scale, moment,
                 np.ascontiguousarray(active), self.dt, out, status)
    ok = status != BAD_INPUT
    S[ok] = out[ok]
    return ok


# -- conversions ------------------------------------------------------------------------------
unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 1e-6),
       st.floats(0.01, 100.0))
def test_euler_from_quat_is_scipys_to_the_bit(q, scale):
    q = np.array(q) * scale  # from_quat normalises: any length
    assert np.array_equal(rp.euler_from_quat(q), _old_euler(q))


@settings(max_examples=200, deadline=None)
@given(st.floats(-np.pi, np.pi), st.sampled_from([-1.0, 1.0]),
       st.sampled_from([0.0, 1e-12, 1e-9, 1e-7, 1.1e-7, 1e-5]), st.floats(-np.pi, np.pi))
def test_euler_from_quat_is_scipys_near_gimbal_lock(phi, side, off, psi):
    theta = side * (np.pi / 2 - off)
    q = Rotation.from_euler("ZYX", [psi, theta, phi]).as_quat()
    assert np.array_equal(rp.euler_from_quat(q), _old_euler(q))
    assert np.array_equal(rp.euler_from_quat(-q), _old_euler(-q))  # the same rotation


def test_states_from_rotorpy_match_the_numpy_formulas_to_the_bit():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(500, 20))
    s[:, 6:10] = rng.normal(size=(500, 4))
    s[:, 10:13] *= 5
    psi = rng.uniform(-20, 20, 500)
    assert np.array_equal(rp.states_from_rotorpy(s, psi), _old_states(s, psi))
    one = rp.state_from_rotorpy(rp._unpack_state(s[0]), psi[0])
    assert np.array_equal(one, _old_states(s[:1], psi[:1])[0])


def test_u_from_ctbm_inverts_ctbm_from_u():
    u = np.random.default_rng(4).normal(size=(7, 4))
    thrust, moment = rp.ctbm_from_u(u, 0.17)
    assert np.allclose(rp.u_from_ctbm(thrust, moment, 0.17), u, rtol=1e-15, atol=0)
    assert rp.u_from_ctbm(1.5, np.array([0.17, 0.0, 0.2]), 0.17).tolist() == [1.5, 1.0, 0.0, 0.2]


# -- winds ------------------------------------------------------------------------------------
def test_batched_dryden_gusts_are_each_gusts_own_bits():
    spec, dt = "dryden:1,-0.5,0,0.8,0.8,0.4,3", 1e-3
    seeds = np.random.SeedSequence(9).spawn(4)
    gusts = [make_wind(spec, dt, np.random.default_rng(s)) for s in seeds]
    solo = [_OldDryden(make_wind(spec, dt, np.random.default_rng(s))) for s in seeds]
    winds = MemberWinds(gusts)
    assert winds.kind == "dryden"
    pos = np.zeros((4, 3))
    for k in range(600):  # past a refill of the drawn uniforms; member 2 sits some steps out
        members = np.array([0, 1, 3]) if 100 <= k < 130 else np.arange(4)
        got = winds.update(k * dt, pos, members)
        want = np.array([solo[b].update(k * dt, None) for b in members])
        assert np.array_equal(got, want), k
    assert np.array_equal(gusts[2].update(0.6, None), solo[2].update(0.6, None))


def test_the_native_plants_wind_series_is_each_gusts_own_bits():
    spec, dt = "dryden:0,1,0,1.2,0.3,0.3", 1e-3
    got = wind_series(spec, dt, 300, 3, seed=5)
    for b, child in enumerate(np.random.SeedSequence(5).spawn(3)):
        solo = _OldDryden(make_wind(spec, dt, np.random.default_rng(child)))
        assert np.array_equal(got[:, b], [solo.update(k * dt, None) for k in range(300)])


def test_constant_and_other_winds_batch_too():
    pos = np.arange(6.0).reshape(2, 3)
    const = MemberWinds([make_wind("constant:1,2,3", 0.01), make_wind("none", 0.01)])
    assert const.kind == "constant"
    assert const.update(0.0, pos, np.array([1, 0])).tolist() == [[0, 0, 0], [1, 2, 3]]
    other = MemberWinds([make_wind("sinusoid:1,0,0,0.25,0,0", 0.01)] * 2)
    assert other.kind == "each"
    assert np.allclose(other.update(1.0, pos, np.arange(2))[:, 0], 1.0)  # sin(2π·0.25·1)


# -- flights ----------------------------------------------------------------------------------
def _flight(task, vehicle, engine, duration, old, monkeypatch):
    sc = load_task(task, vehicle, rotorpy_engine=engine)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": duration})})
    if task == "motor-loss":  # the loss within the flight
        sc = sc.model_copy(update={"faults": sc.faults.model_copy(update={"motor_loss_t": 0.03})})
    with monkeypatch.context() as m:
        if old:
            init = rp.RotorPyPlant.__init__

            def old_init(self, *a, **k):
                init(self, *a, **k)
                self._old_winds = [_OldDryden(w) if isinstance(w, DrydenGust) else w
                                   for w in self.winds]

            m.setattr(rp.RotorPyPlant, "__init__", old_init)
            m.setattr(rp.RotorPyPlant, "step", _old_step)
        return simulate(sc, "se3", batch=3, plant=rp.RotorPy(), log_signals=True)


@pytest.mark.parametrize("task, vehicle, engine, duration", [
    ("hover-gusts", "hummingbird", "compiled", 0.2),
    ("hover-gusts", "crazyflie", "compiled", 0.2),
    ("motor-loss", "hummingbird", "compiled", 0.1),
    ("force", "crazyflie", "compiled", 0.1),
    ("hover-gusts", "crazyflie", "rotorpy", 0.03),
])
def test_a_flight_is_the_old_glues_to_the_bit(task, vehicle, engine, duration, monkeypatch):
    new = _flight(task, vehicle, engine, duration, False, monkeypatch)
    ref = _flight(task, vehicle, engine, duration, True, monkeypatch)
    for name in ("x", "u_cmd", "infeasible", "saturated"):
        assert np.array_equal(getattr(new, name), getattr(ref, name), equal_nan=True), name
    # to rounding of the largest input (the moments are differences of rotor forces)
    np.testing.assert_allclose(new.u, ref.u, rtol=0, atol=1e-14 * np.nanmax(np.abs(ref.u)))
    assert new.signals.keys() == ref.signals.keys()
    for name, v in ref.signals.items():
        assert np.array_equal(new.signals[name], v, equal_nan=True), name
    assert np.abs(new.signals["rotorpy.wind"]).max() > 0 or task != "hover-gusts"
