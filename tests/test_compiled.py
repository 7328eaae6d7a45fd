"""The compiled loop gives the Python loop's results to the last bit.

Each case flies a short run twice, once compiled (the default) and once on the Python path
(``QUADSMC_COMPILED=0``), and compares everything a result holds: states, inputs, flags,
every logged signal (order and dtype included), the estimator truth, divergence codes, times
and the freeze, status and message, and the progress calls.
"""

import numpy as np
import pytest

from quadsmc import load_scenario, simulate
from quadsmc.controllers import make_controller
from quadsmc.controllers.compiled import compiled_form
from quadsmc.controllers.nn_fismc import NNFISMC
from quadsmc.simulation.compiled import ENV_COMPILED

from compiled_cases import MODES, _assert_identical, _both, _sc


CASES = {
    # the paper cascade on the paper's scenario, three members with their own uncertainty
    "paper-shaped": (lambda: _sc("paper-shaped", 0.3, uncertainty={"mode": "uniform"}),
                     None, dict(batch=3, log_signals=True)),
    # real rotors: allocation, motor lag, anti-windup in both halves, multi-rate position
    "paper-rotors": (lambda: _sc("paper-rotors", 0.3,
                                 controller={"cascade": {"position_every": 2}}),
                     None, dict(batch=2, log_signals=True)),
    "pid-rotors": (lambda: _sc("paper-rotors", 0.3), "pid", dict(batch=2, log_signals=True)),
    # faults, sensor noise and delay, two plant steps per control step, default signals
    "pid-faults-noise": (lambda: _sc("hover", 0.3, simulation={"control_every": 2},
                                     sensors={"noise_std": [1e-3] * 12, "delay": 0.004},
                                     faults={"payload": 0.3, "payload_t": 0.1,
                                             "motor_loss": [0.2, 0, 0, 0], "motor_loss_t": 0.15,
                                             "force": [0.4, -0.2, 0.1]}),
                         None, dict(batch=2)),
    "paper-faults-noise": (lambda: _sc("paper-shaped", 0.3,
                                       sensors={"noise_std": [1e-4] * 12, "delay": 0.002},
                                       faults={"payload": 0.2, "payload_t": 0.1,
                                               "torque": [0.01, 0.0, -0.02]}),
                           None, dict(batch=1)),
    # member 1 tips over at once: it is frozen, the others fly on
    "partial": (lambda: _sc("paper-shaped", 0.2), None,
                dict(batch=3, x0=[[0.0] * 12, [0, 0, 0, 1.55, 0, 0, 0, 0, 0, 30.0, 0, 0],
                                  [0.0] * 12], log_signals=True)),
    # every member beyond the bound at the first step: the run stops
    "all-diverged": (lambda: _sc("step-1m", 0.2, simulation={"divergence_bound": 0.5}),
                     "pid", dict(batch=2, log_signals=True)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_loop_is_bit_identical_to_the_python_loop(monkeypatch, case):
    make, controller, kw = CASES[case]
    a, b = _both(monkeypatch, make(), controller, **kw)
    _assert_identical(a, b)
    if case == "partial":
        assert a.status == "partial" and a.diverged.tolist() == [False, True, False]
    if case == "all-diverged":
        assert a.status == "failed"


def test_what_the_compiled_loop_does_not_know_keeps_the_python_path():
    sc = load_scenario("paper-shaped")
    p, dt = sc.nominal_params(), sc.simulation.dt
    assert compiled_form(make_controller("nn-bftsmc+nn-fismc", p, dt), 2) is not None
    assert compiled_form(make_controller("pid", p, dt), 2) is not None
    assert compiled_form(make_controller("nn-bftsmc+fsmc", p, dt), 2) is not None
    assert compiled_form(make_controller("se3", p, dt), 2) is not None
    # the fractional memory modes without a compiled kernel
    for law in ("fsmc", "nn-fismc"):
        for memory in ("full", "window"):
            other = make_controller(f"nn-bftsmc+{law}", p, dt, attitude_gains={"memory": memory})
            assert compiled_form(other, 2) is None
        caputo = make_controller(f"nn-bftsmc+{law}", p, dt, attitude_gains={"caputo": True})
        assert compiled_form(caputo, 2) is None
    # a whole-vehicle law over se3's step, as l1-se3 is: its step is not se3's kernel
    se3 = make_controller("se3", p, dt)

    class Augmented(type(se3)):
        def step(self, t, x, ref, state):
            return super().step(t, x, ref, state)

    se3.__class__ = Augmented
    assert compiled_form(se3, 2) is None
    # a user's subclass (here an estimate hook) is not the shipped law
    cascade = make_controller("nn-bftsmc+nn-fismc", p, dt)

    class Oracle(NNFISMC):
        def _estimates(self, t, x, sl, state):
            return None

    cascade.attitude.__class__ = Oracle
    assert compiled_form(cascade, 2) is None


def test_per_member_references_and_disturbances_are_bit_identical(monkeypatch):
    """simulate_scenarios: one reference and disturbance per member (Track (N+1, B, 4),
    DisturbanceSet), both loops."""
    from quadsmc import simulate_scenarios

    scs = [_sc("paper-shaped", 0.2), _sc("paper-xy-strong", 0.2)]
    out = {}
    for mode in ("1", "0"):
        monkeypatch.setenv(ENV_COMPILED, mode)
        out[mode] = simulate_scenarios(scs, log_signals=True)
    for a, b in zip(out["1"], out["0"]):
        _assert_identical(a, b)


# -- a plant defined outside the package ---------------------------------------------------

def test_a_plant_of_ones_own_joins_the_compiled_loop(monkeypatch):
    """A plant written as a record and two kernels (docs/architecture.md, "a plant"): a point
    mass in z with a per-member drag and a per-step push, flown with pid by both loops."""
    from typing import NamedTuple

    from numba import njit

    from quadsmc.model.plant import CompiledPlant, Plant

    class Point(NamedTuple):
        m: float
        g: float
        dt: float
        drag: np.ndarray  # (B,)
        per_member = ("drag",)

    @njit
    def step(p, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated):
        x_new = np.empty_like(x)
        for b in range(x.shape[0]):
            for i in range(12):
                x_new[b, i] = x[b, i]
            for i in range(4):
                u_app[b, i] = u_cmd[b, i]
                u_alloc[b, i] = u_cmd[b, i]
            infeasible[b] = u_cmd[b, 0] < 0
            saturated[b] = False
            acc = u_cmd[b, 0] / p.m - p.g - p.drag[b] * x[b, 8] + d[b, 0]
            x_new[b, 8] = x[b, 8] + p.dt * acc
            x_new[b, 2] = x[b, 2] + p.dt * x_new[b, 8]
        return x_new, 0

    @njit
    def signals(p, u_alloc, fsig, bsig, fc, bc):
        for b in range(u_alloc.shape[0]):
            fsig[b, fc] = u_alloc[b, 0] / p.m

    Point.__compiled_plant__ = CompiledPlant(step, signals)

    class PointPlant(Plant):
        name = "point"
        compiled_signals = (("specific_thrust", False, 0),)
        block = 64

        def __init__(self, batch, m, dt):
            super().__init__()
            self.rec = Point(m, 9.81, dt, np.linspace(0.1, 0.5, batch))
            self.dt = dt

        def start(self, x0):
            pass

        def compiled(self):
            return self.rec

        def disturbance_steps(self, i, n):  # a push of 0.5 m/s² from plant step 50 on
            k = np.arange(i, i + n)[:, None, None]
            return np.where(k >= 50, 0.5, 0.0) * np.ones((1, self.rec.drag.size, 1))

        def step(self, t, i, x, u_cmd, active):
            B = x.shape[0]
            u_app, u_alloc = np.empty((B, 4)), np.empty((B, 4))
            inf, sat = np.empty(B, bool), np.empty(B, bool)
            x_new, _ = step(self.rec, t, x, u_cmd, self.disturbance_steps(i, 1)[0], ~active,
                            u_app, u_alloc, inf, sat)
            self.u_allocated = u_alloc
            self.signals = {"specific_thrust": u_alloc[:, 0] / self.rec.m}
            return x_new, u_app, inf, sat

    sc = _sc("hover", 0.2)
    p = sc.nominal_params()
    a, b = _both(monkeypatch, sc, "pid", batch=3, log_signals=True,
                 plant=PointPlant(3, p.m, sc.simulation.dt))
    _assert_identical(a, b)
    assert a.signals["specific_thrust"].shape == (3, a.u.shape[1])
    assert not np.array_equal(a.x[0], a.x[2])  # each member its own drag


# -- a user's law from docs/controllers.md -------------------------------------------------

def _user_law(tmp_path, monkeypatch, name="mylaw"):
    import importlib
    import pathlib
    import re
    import sys

    doc = (pathlib.Path(__file__).parents[1] / "docs" / "controllers.md").read_text()
    code = re.search(r"<!-- mylaw.py -->\n```python\n(.*?)```", doc, re.S).group(1)
    assert len([ln for ln in code.splitlines() if ln.strip()]) <= 40  # lines of code
    (tmp_path / f"{name}.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop(name, None)
    return importlib.import_module(name)


def test_a_users_law_runs_compiled_bit_identical(tmp_path, monkeypatch):
    _user_law(tmp_path, monkeypatch)
    for mode in ("ideal", "rotors", "faults-noise-delay"):
        a, b = _both(monkeypatch, MODES[mode](), "mylaw:Mine", batch=2, log_signals=True)
        _assert_identical(a, b)
        assert list(a.signals)[0] == "e"


def test_a_users_law_holds_hover_and_reaches_a_step(tmp_path, monkeypatch):
    """The documented law is a PD on a double integrator near hover: from rest at 0 to a
    1 m step in x its error decays as the closed form of ë = −k_p e − k_d ė (k_p = k_d = 4,
    critically damped: e(t) = −(1 + 2t) e^(−2t)), within the attitude loop's lag."""
    _user_law(tmp_path, monkeypatch)
    sc = _sc("step-1m", 4.0, actuators={"mode": "ideal"})  # nominal vehicle, still air
    res = simulate(sc, "mylaw:Mine")
    t = res.t
    e = res.x[0, :, 0] - 1.0
    closed = -(1 + 2 * t) * np.exp(-2 * t)
    assert res.success
    assert np.max(np.abs(e - closed)) < 0.05
    assert abs(res.x[0, -1, 2] - res.ref.r[-1, 2]) < 1e-3


def test_a_broken_compiled_form_is_named_before_the_run(tmp_path, monkeypatch):
    from quadsmc.controllers.compiled import CompiledFormError

    mod = _user_law(tmp_path, monkeypatch)
    sc = MODES["ideal"]()

    class NoBatch(mod.Mine):
        def compiled_records(self, state, batch):
            g, s = super().compiled_records(state, batch)
            return g, mod.State(np.zeros(3))

    with pytest.raises(CompiledFormError, match=r"'mine'.*state field 'e'.*leading axis"):
        simulate(sc, NoBatch(sc.nominal_params(), sc.simulation.dt))

    class Missing(mod.Mine):
        compiled = mod.CompiledLaw(signals=(("e", False, 3),))

    with pytest.raises(CompiledFormError, match=r"'mine'.*compiled.step is missing"):
        simulate(sc, Missing(sc.nominal_params(), sc.simulation.dt))

    from numba import njit

    @njit
    def bad(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
        u[0, 0] = g.no_such_gain

    class Typo(mod.Mine):
        compiled = mod.CompiledLaw(step=bad, signals=(("e", False, 3),))

    with pytest.raises(CompiledFormError, match=r"'mine'.*does not compile"):
        simulate(sc, Typo(sc.nominal_params(), sc.simulation.dt))


def test_the_cli_flies_a_users_law_and_names_a_broken_one(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys

    mod = _user_law(tmp_path, monkeypatch)
    (tmp_path / "broken.py").write_text(
        "import numpy as np\nfrom mylaw import Mine, State\n\n"
        "class NoBatch(Mine):\n"
        "    def compiled_records(self, state, batch):\n"
        "        return super().compiled_records(state, batch)[0], State(np.zeros(3))\n")
    import pathlib
    import re

    import quadsmc

    hover = (pathlib.Path(quadsmc.__file__).parent / "scenarios" / "hover.toml").read_text()
    sc = tmp_path / "short.toml"
    sc.write_text(re.sub(r"(?m)^duration = .*$", "duration = 0.2", hover))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    run = lambda c: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "quadsmc.cli", "simulate", str(sc), "--controller", c,
         "--out", str(tmp_path / c.replace(":", "_"))], env=env, capture_output=True,
        text=True, cwd=tmp_path)
    ok = run("mylaw:Mine")
    assert ok.returncode == 0, ok.stderr
    bad = run("broken:NoBatch")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("error: controller 'mine': state")
    assert "Traceback" not in bad.stderr
    assert not (tmp_path / "broken_NoBatch").exists()
    assert mod.Mine.name == "mine"


# -- threads: the batch split over cores gives the same bits -------------------------------

@pytest.mark.parametrize("case", ["paper-faults-noise", "pid-faults-noise", "partial",
                                  "all-diverged"])
def test_the_same_bits_at_any_number_of_threads(case):
    make, controller, kw = CASES[case]
    kw = {**kw, "batch": max(kw.get("batch", 1), 5)}
    if "x0" in kw:
        kw["x0"] = np.resize(kw["x0"], (5, 12))
    runs = [simulate(make(), controller, threads=n, **kw) for n in (1, 2, 3, 4)]
    for other in runs[1:]:
        _assert_identical(runs[0], other)


@pytest.mark.dask
def test_the_same_bits_in_a_dask_worker_process_as_in_the_main_process():
    """A campaign's chunk runs in a worker process (one thread there, its own Numba caches
    loaded): the same bits as here at four threads."""
    import os

    distributed = pytest.importorskip("distributed")
    cases = [(make(), controller, {**kw, "batch": max(kw.get("batch", 1), 4)})
             for make, controller, kw in (CASES["paper-faults-noise"], CASES["pid-faults-noise"])]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        assert os.getpid() not in client.run(os.getpid).values()
        there = client.gather([client.submit(simulate, sc, controller, pure=False, **kw)
                               for sc, controller, kw in cases])
    for (sc, controller, kw), far in zip(cases, there):
        _assert_identical(simulate(sc, controller, threads=4, **kw), far)


def test_threads_switch_is_checked(monkeypatch):
    from quadsmc.simulation.compiled import ENV_THREADS, default_threads, threads_for

    monkeypatch.setenv(ENV_THREADS, "3")
    assert default_threads() == 3 and threads_for(2) == 2
    monkeypatch.setenv(ENV_THREADS, "zero")
    with pytest.raises(ValueError, match="QUADSMC_THREADS = 'zero': expected an integer >= 1"):
        default_threads()
    with pytest.raises(ValueError, match="threads = 0"):
        threads_for(4, 0)


# -- random scenarios: both loops agree ----------------------------------------------------

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(controller=st.sampled_from(["nn-bftsmc+nn-fismc", "pid", "pid-pos+nn-fismc",
                                   "nn-bftsmc+pid-att"]),
       base=st.sampled_from(["paper-shaped", "paper-rotors", "hover", "circle"]),
       delta=st.floats(0.0, 0.4), batch=st.integers(1, 4), every=st.integers(1, 3),
       position_every=st.integers(1, 3), delay=st.integers(0, 3),
       noise=st.sampled_from([0.0, 1e-4, 1e-3]), force=st.floats(-1.0, 1.0),
       threads=st.integers(1, 3))
def test_random_scenarios_compiled_equals_python(monkeypatch, controller, base, delta, batch,
                                                 every, position_every, delay, noise, force,
                                                 threads):
    sc = _sc(base, 0.15, uncertainty={"mode": "uniform", "delta": delta},
             simulation={"control_every": every, "dt": 0.001},
             controller={"cascade": {"position_every": position_every}},
             sensors={"noise_std": [noise] * 12, "delay": 0.001 * delay},
             faults={"force": [force, 0.0, 0.0]})
    monkeypatch.setenv("QUADSMC_THREADS", str(threads))
    a, b = _both(monkeypatch, sc, controller, batch=batch, log_signals=True)
    _assert_identical(a, b)


def test_per_member_gains_and_a_state_set_before_the_run_are_bit_identical(monkeypatch):
    """Gain rows per member (se3, both ADRC halves) and the observer started by hand through
    an instance's ``init`` (the study's zero start) reach the compiled loop as they reach the
    Python one."""
    from quadsmc.studies.actuator_diagnosis import zero_start

    sc = MODES["rotors"]()
    p, dt = sc.nominal_params(), sc.simulation.dt
    se3 = make_controller("se3", p, dt, gains={"kx": [[4, 4, 16], [6, 6, 25]],
                                                "kOmega": [[30, 30, 16], [20, 20, 12]]})
    adrc = make_controller("adrc-pos+adrc", p, dt, anti_windup=True,
                           position_gains={"omega_o": [[6.0], [9.0]]},
                           attitude_gains={"omega_c": [[4, 15, 15, 8], [5, 12, 12, 6]]})
    started = zero_start(make_controller("adrc-pos+adrc", p, dt, anti_windup=True),
                         sc.initial.state)
    runs = {}
    for name, ctrl in (("se3", se3), ("adrc", adrc), ("started", started)):
        assert compiled_form(ctrl, 2) is not None
        runs[name], b = _both(monkeypatch, sc, ctrl, batch=2, log_signals=True)
        _assert_identical(runs[name], b)
    for name in ("se3", "adrc"):   # the rows are used: the two members fly differently
        assert not np.array_equal(runs[name].u_cmd[0], runs[name].u_cmd[1])
    # the hand-set start is used: z3 = 0, not −g, so the first thrust is m0 g lower
    # (u1 = (… − z3)/b0, b0 = 1/m0 level)
    default = simulate(sc, make_controller("adrc-pos+adrc", p, dt, anti_windup=True), batch=2)
    drop = default.u_cmd[:, 0, 0] - runs["started"].u_cmd[:, 0, 0]
    np.testing.assert_allclose(drop, p.m * p.g, rtol=1e-12)


def test_two_laws_with_records_of_one_layout_each_fly_their_own(tmp_path, monkeypatch):
    """Numba's call-time type cache sees only a tuple's elements: the loop must still tell two
    record classes with the same fields apart (the second law here adds 1 N of thrust)."""
    from typing import NamedTuple

    from numba import njit

    mod = _user_law(tmp_path, monkeypatch)

    class Gains2(NamedTuple):
        m: float; g: float; l: float; I: np.ndarray; kp: float; kd: float; ka: float; kw: float  # noqa: E702

    class State2(NamedTuple):
        e: np.ndarray

    @njit
    def step2(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
        mod.step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc)
        for b in range(x.shape[0]):
            u[b, 0] += 1.0

    class Other(mod.Mine):
        compiled = mod.CompiledLaw(step=step2, signals=(("e", False, 3),))

        def compiled_records(self, state, batch):
            g, s = super().compiled_records(state, batch)
            return Gains2(*g), State2(*s)

    sc = MODES["ideal"]()
    p, dt = sc.nominal_params(), sc.simulation.dt
    a = simulate(sc, mod.Mine(p, dt))
    b = simulate(sc, Other(p, dt))
    np.testing.assert_allclose(b.u_cmd[0, 0, 0] - a.u_cmd[0, 0, 0], 1.0, rtol=1e-12)
