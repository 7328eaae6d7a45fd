"""The Gymnasium environments (docs/envs.md): Gymnasium's own checker, seeding, the vector
environment against single ones, the residual mode against quadsmc.simulate to the bit, the
observation, reward and termination on hand-made states, and the errors on bad input."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import quadsmc  # noqa: E402
import quadsmc.envs  # noqa: E402,F401
from quadsmc.envs import ENV_IDS, EnvSetupError, QuadEnv, QuadVectorEnv  # noqa: E402
import quadsmc.envs.batch as batch_module  # noqa: E402
from quadsmc.envs.reward import RewardWeights, reward_rows  # noqa: E402
from quadsmc.envs.task import load_env_scenario  # noqa: E402
from quadsmc.model.vehicles import apply_uncertainty  # noqa: E402
from quadsmc.studies.benchmark import TASKS  # noqa: E402
from quadsmc.studies.draws import RunNoise, sample_runs  # noqa: E402
from quadsmc.studies.montecarlo_config import montecarlo_config  # noqa: E402


def _short(task, seconds):
    sc = load_env_scenario(task)
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": seconds})})


def _campaign_runs(sc, controller, runs, seed=0):
    """The benchmark's runs as quadsmc.simulate flies them (draws.simulate_runs' set-up)."""
    cfg = montecarlo_config(sc)
    d = sample_runs(sc, runs, seed=seed, config=cfg)
    dist = sc.disturbance.disturbance()
    if cfg.disturbance.active:
        dist = dist.with_draws(scale=d.scale, shift=d.shift)
    return quadsmc.simulate(sc, controller, batch=len(runs),
                            params=apply_uncertainty(sc.nominal_params(), d.factors),
                            disturbance=dist, x0=d.x0, rng=RunNoise(seed, d.runs),
                            log_signals=False,
                            faults=sc.faults.faults(sc.nominal_params(),
                                                    [(seed, r) for r in runs]))


def test_every_task_is_registered_with_its_vector_entry_point():
    ids = set(gym.registry)
    assert {f"quadsmc/{t}-v0" for t in TASKS} | {"quadsmc/scenario-v0"} <= ids
    assert set(ENV_IDS) <= ids
    env = gym.make_vec("quadsmc/step-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       quick=True)
    assert isinstance(env, QuadVectorEnv) and env.num_envs == 2


@pytest.mark.parametrize("mode", ["rotors", "rates", "residual"])
def test_check_env_passes_in_every_mode(mode):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("quadsmc/step-v0", quick=True, mode=mode)
    check_env(env.unwrapped, skip_render_check=True)


def test_a_scenario_file_by_path(tmp_path):
    from importlib import resources

    path = resources.files("quadsmc").joinpath("scenarios", "hover.toml")
    env = gym.make("quadsmc/scenario-v0", path=str(path))
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape


def test_seeded_resets_are_reproducible():
    env = QuadEnv("noisy", quick=True)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.2, 0.2, (30, 4))
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=7)
        traj = [obs] + [env.step(a)[0] for a in acts]
        runs.append((info["run"], np.array(traj)))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1])
    _, other = env.reset(seed=8)
    assert other["run"] != runs[0][0]


def _fly_beside(vec, singles, acts, seed, check=None) -> int:
    """Step the vector env and its single twins (seeded seed + b, reset by hand as
    Gymnasium's NEXT_STEP autoreset does) on ``acts``, asserting every member's observation,
    reward and ends equal its twin's (and ``check(b, env, info)``); returns the episode ends."""
    obs, _ = vec.reset(seed=seed)
    assert np.array_equal(obs, np.array([e.reset(seed=seed + b)[0] for b, e in enumerate(singles)]))
    done, ends = [False] * len(singles), 0
    for a in acts:
        obs, rew, term, trunc, info = vec.step(a)
        for b, e in enumerate(singles):
            if done[b]:
                o, r, te, tr = e.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(a[b])
            done[b] = te or tr
            ends += done[b]
            assert np.array_equal(o, obs[b]) and r == rew[b] and (te, tr) == (term[b], trunc[b])
            if check is not None:
                check(b, e, info)
    return ends


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("mode,seconds", [("rotors", 1.0), ("residual", 0.04)])
def test_vector_env_equals_single_envs_to_the_bit(mode, seconds, threads, monkeypatch):
    """B members with autoreset (crashes under random rotor speeds; truncations in the short
    residual task), their step on one thread or split over three, against B single
    environments seeded seed + b, reset by hand as Gymnasium's NEXT_STEP autoreset does."""
    sc = _short("noisy", seconds)
    B, steps, seed = 3, 120, 11
    vec = QuadVectorEnv(B, scenario=sc, mode=mode, threads=threads)
    monkeypatch.setattr(batch_module, "_MEMBERS_PER_THREAD", 1)  # split even three members
    singles = [QuadEnv(scenario=sc, mode=mode) for _ in range(B)]
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (steps, B, 4)).astype(np.float32)
    if mode == "residual":
        acts *= 0.3
    else:  # rotors 1 and 2 fast, 3 and 4 slow: the vehicle flips within a tenth of a second
        acts[..., :2] = np.abs(acts[..., :2])
        acts[..., 2:] = -np.abs(acts[..., 2:])
    assert _fly_beside(vec, singles, acts, seed) >= 2  # the autoreset was exercised


def test_same_step_autoreset_keeps_the_final_observation():
    sc = _short("step", 1.0)
    B, seed = 2, 4
    vec = QuadVectorEnv(B, scenario=sc, autoreset_mode="SameStep")
    singles = [QuadEnv(scenario=sc) for _ in range(B)]
    vec.reset(seed=seed)
    for b, e in enumerate(singles):
        e.reset(seed=seed + b)
    a = np.array([[1.0, 1.0, -1.0, -1.0]] * B)  # flips within a tenth of a second
    ended = 0
    for _ in range(120):
        obs, rew, term, trunc, info = vec.step(a)
        for b, e in enumerate(singles):
            o, r, te, tr, _ = e.step(a[b])
            assert r == rew[b] and te == term[b] and tr == trunc[b]
            if te or tr:
                ended += 1
                assert info["_final_obs"][b] and np.array_equal(info["final_obs"][b], o)
                o = e.reset()[0]
            assert np.array_equal(o, obs[b])
    assert ended >= 2
    with pytest.raises(ValueError, match="autoreset_mode = 'Later'"):
        QuadVectorEnv(1, scenario=sc, autoreset_mode="Later")


@pytest.mark.parametrize("task,controller", [("step", "pid"), ("noisy", "pid"),
                                             ("payload", "pid"), ("force", "pid"),
                                             ("circle-slow", "mpc-pos+indi")])
def test_residual_with_zero_action_is_the_controller_to_the_bit(task, controller):
    """The benchmark's runs 0-2, flown by the controller through quadsmc.simulate and by the
    residual environment with a zero action: every state and applied input the same bits
    (an MPC previewing the task's reference in both)."""
    sc = load_env_scenario(task, quick=True)
    runs = [0, 1, 2]
    res = _campaign_runs(sc, controller, runs)
    env = QuadVectorEnv(3, scenario=sc, mode="residual", controller=controller)
    env.reset(options={"runs": runs})
    X, U = [env.batch.x.copy()], []
    for _ in range(sc.simulation.n_steps):
        env.step(np.zeros((3, 4)))
        X.append(env.batch.x.copy())
        U.append(env.batch.u_app.copy())
    assert np.array_equal(np.stack(X, 1), res.x)
    assert np.array_equal(np.stack(U, 1), res.u)


def test_observation_is_the_error_in_body_axes():
    """Yawed by 90°: a world +x position error is a body −y error (R_z(90°)ᵀ e)."""
    env = QuadEnv("step", quick=True)
    env.reset(seed=0)
    b = env.batch
    r = b.ref[0][0]
    xm = np.zeros(12)
    xm[:3] = r[:3] + [1.0, 0.0, 0.0]
    xm[5] = r[3] + np.pi / 2
    b.xm[0] = xm
    b._observe(np.ones(1, bool))
    assert np.allclose(b.obs[0, :3], [0.0, -1.0, 0.0], atol=1e-12)
    assert np.isclose(b.obs[0, 8], np.pi / 2)


def test_reward_on_hand_made_states():
    """SPEC §15.5 by hand: 5 m off, 2 m/s off, a 3-4-5 body rate at zero attitude (body
    rates = Euler rates there), an action step of 1, dt_c = 0.01; the crash once."""
    S = np.array([4.0, 1.0, 1.0, 0.1])
    u_hover = np.array([4.0, 0, 0, 0])
    ref_r = np.array([[0.0, 0.0, 1.0, 0.0]] * 2)
    ref_dr = np.zeros((2, 4))
    x = np.zeros((2, 12))
    x[:, :3] = [3.0, 4.0, 1.0]  # 5 m from the reference
    x[:, 6:9] = [0.0, 0.0, 2.0]
    x[:, 9:12] = [0.0, 3.0, 4.0]
    u = np.array([[6.0, 1.0, 0.0, 0.0]] * 2)
    a = np.array([[1.0, 0, 0, 0]] * 2)
    prev = np.zeros((2, 4))
    out = np.zeros(2)
    reward_rows(np.ones(2, bool), x, np.array([1, 1]), ref_r, ref_dr, u, a, prev,
                np.array([0, 2]), S, u_hover, RewardWeights().array(), 0.01, out)
    expected = -(5.0 + 0.1 * 2.0 + 0.05 * 5.0 + 0.01 * 1.0) * 0.01
    assert out[0] == pytest.approx(expected)
    assert out[1] == pytest.approx(expected - 10.0)
    # the two optional terms, off by SPEC's defaults
    w = RewardWeights(alive=1.0, effort=0.1)
    reward_rows(np.ones(2, bool), x, np.array([1, 1]), ref_r, ref_dr, u, a, prev,
                np.array([0, 2]), S, u_hover, w.array(), 0.01, out)
    effort = ((6 - 4) / 4) ** 2 + 1.0
    assert out[0] == pytest.approx(expected - (0.1 * effort / 4 - 1.0) * 0.01)


@pytest.mark.parametrize("state,code", [
    ({3: 1.6}, 2),           # roll beyond π/2
    ({0: 50.0}, 3),          # beyond the 20 m divergence bound
    ({6: np.nan}, 1),        # non-finite
])
def test_termination_on_divergence(state, code):
    env = QuadEnv("step", quick=True)
    env.reset(seed=0)
    for i, v in state.items():
        env.batch.x[0, i] = v
    _, r, term, trunc, info = env.step(np.zeros(4))
    assert term and not trunc and info["divergence"] == code
    assert r <= -RewardWeights().crash
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


def test_position_bound_terminates_earlier():
    env = QuadEnv("step", quick=True, position_bound=0.5)
    env.reset(seed=0)
    env.batch.x[0, 0] = env.batch.ref[0][1, 0] + 0.6
    assert env.step(np.zeros(4))[2]


def test_truncation_at_the_task_duration():
    sc = _short("step", 0.02)
    env = QuadEnv(scenario=sc, mode="residual")
    env.reset(seed=0)
    flags = [env.step(np.zeros(4))[2:4] for _ in range(sc.simulation.n_steps)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_rotorpy_vehicle_parameters_on_our_plant():
    pytest.importorskip("rotorpy")
    from quadsmc.plants.rotorpy import quad_params_from_rotorpy, rotorpy_vehicle

    env = QuadEnv("hover-gusts", plant="crazyflie", quick=True)
    env.reset(seed=0)
    p = quad_params_from_rotorpy(rotorpy_vehicle("crazyflie"), "crazyflie")
    assert env.scenario.nominal_params().m == p.m
    assert env.scenario.disturbance.wind  # the wind stays; our plant flies it
    env.step(np.zeros(4))


def test_bad_input_is_named():
    with pytest.raises(EnvSetupError, match="task = 'nope'"):
        QuadEnv("nope")
    with pytest.raises(EnvSetupError, match="exactly one"):
        QuadEnv()
    with pytest.raises(EnvSetupError, match="plant = 'mars'"):
        QuadEnv("step", plant="mars")
    with pytest.raises(EnvSetupError, match="mode = 'torques'"):
        QuadEnv("step", mode="torques")
    with pytest.raises(EnvSetupError, match="reward.speed"):
        QuadEnv("step", reward={"speed": 1.0})
    with pytest.raises(EnvSetupError, match="controller = 'nope'"):
        QuadEnv("step", mode="residual", controller="nope")
    with pytest.raises(EnvSetupError, match="path = "):
        QuadEnv(path="/no/such/file.toml")
    env = QuadEnv("step", quick=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action\[1\] = 2.0: outside the action space"):
        env.step(np.array([0.0, 2.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    vec = QuadVectorEnv(2, task="step", quick=True)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\[1, 0\] = nan"):
        vec.step(np.array([[0.0] * 4, [np.nan, 0, 0, 0]]))


def test_estimates_are_the_controllers_logged_signals():
    """With estimates=True the observation ends with the controller's declared estimates, as
    quadsmc.simulate logs them (ADRC's extended states z3 on both halves)."""
    sc = _short("step", 0.02)
    env = QuadVectorEnv(2, scenario=sc, mode="residual", controller="adrc-pos+adrc",
                        estimates=True)
    names = [n for n, b, _, _ in env.batch.form.signals
             if n in set(env.batch.ctrl.estimates().values()) and not b]
    assert sorted(names) == ["att.z3", "pos.z3"]
    cfg = montecarlo_config(sc)
    d = sample_runs(sc, [0, 1], seed=0, config=cfg)
    res = quadsmc.simulate(sc, "adrc-pos+adrc", batch=2,
                           params=apply_uncertainty(sc.nominal_params(), d.factors), x0=d.x0,
                           rng=RunNoise(0, d.runs), log_signals=tuple(names))
    env.reset(options={"runs": [0, 1]})
    for k in range(sc.simulation.n_steps - 1):
        obs = env.step(np.zeros((2, 4)))[0]
        want = np.concatenate([res.signals[n][:, k].reshape(2, -1) for n in names], axis=1)
        assert obs.shape[1] == 19 + want.shape[1]
        assert np.array_equal(obs[:, 19:], want.astype(np.float32))


def _with_drawn_disturbances(seconds):
    """paper-rotors (expression disturbances) with per-run amplitude and shift draws."""
    from importlib import resources

    sc = load_env_scenario(path=str(resources.files("quadsmc").joinpath("scenarios",
                                                                         "paper-rotors.toml")))
    mc = {**sc.montecarlo, "disturbance": {"scale": {"all": [0.5, 1.5]},
                                           "shift": {"all": [0.0, 12.566]}}}
    return sc.model_copy(update={"montecarlo": mc, "simulation": sc.simulation.model_copy(
        update={"duration": seconds})})


_PREFETCH_CASES = {
    "drawn-disturbances": lambda: _with_drawn_disturbances(0.05),
    "wind": lambda: _short("hover-gusts", 0.6),
    "noise": lambda: _short("noisy", 0.6),
}


@pytest.mark.parametrize("ahead", [1, 3])
@pytest.mark.parametrize("case", sorted(_PREFETCH_CASES))
def test_runs_set_up_ahead_equal_single_envs(case, ahead):
    """Members whose next runs were set up ahead (after every reset, ahead = 1, or once all
    three lack one, so that a member can reset before and sets up the others with its own)
    against single environments that set each run up at its reset: per-member disturbance
    rows, winds and noise streams the same bits."""
    sc = _PREFETCH_CASES[case]()
    B, steps, seed = 3, 150, 5
    vec = QuadVectorEnv(B, scenario=sc)
    vec._batch_ahead = ahead
    singles = [QuadEnv(scenario=sc) for _ in range(B)]
    acts = np.random.default_rng(2).uniform(-1, 1, (steps, B, 4))
    acts[..., :2] = np.abs(acts[..., :2])  # flips within a tenth of a second: many resets
    acts[..., 2:] = -np.abs(acts[..., 2:])
    def same_run(b, e, info):
        assert info["run"][b] == e.batch.runs[0]
        assert np.array_equal(vec.batch.dbuf[b], e.batch.dbuf[0])

    assert _fly_beside(vec, singles, acts, seed, same_run) >= 6


def test_a_prefetched_reset_equals_the_reset_that_sets_the_run_up():
    sc = _with_drawn_disturbances(0.2)
    runs = [3, 17, 2**31 - 2]
    a, b = batch_module.Batch(sc, 3), batch_module.Batch(sc, 3)
    a.prefetch([2, 0, 1], [runs[2], runs[0], runs[1]])
    assert [a.ahead(i) for i in range(3)] == runs and b.ahead(0) is None
    a.reset_members(range(3), runs)
    b.reset_members(range(3), runs)
    assert a.ahead(0) is None  # used up
    names = ("x", "xm", "omega", "obs", "dbuf", "nbuf", "delay_buf", "runs")
    for name in names:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for ra, rb in zip(a.plant[:4], b.plant[:4]):
        assert np.array_equal(ra, rb)
    act, on = np.full((3, 4), 0.1), np.ones(3, bool)
    for _ in range(20):
        a.step(act, on)
        b.step(act, on)
    for name in names + ("reward",):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    # a setup ahead for another run is not used
    a.prefetch([0], [4])
    a.reset_members([0], [5])
    b.reset_members([0], [5])
    assert np.array_equal(a.x, b.x) and a.runs[0] == 5
