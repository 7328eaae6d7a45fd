"""The compiled run streams (quadsmc.studies.streams) against NumPy's Generator, and the
campaign's draws (sample_runs) against the run-by-run Generator loop they replace, to the bit."""

import numpy as np
import pytest

from quadsmc import load_scenario
from quadsmc.model.vehicles import UNCERTAIN_FIELDS, sample_uncertainty
from quadsmc.studies.benchmark import TASKS, load_task
from quadsmc.studies.draws import run_generator, sample_runs
from quadsmc.studies.montecarlo_config import montecarlo_config
from quadsmc.studies.streams import doubles


def _numpy(seed, run, stream, n):
    return np.random.default_rng(np.random.SeedSequence([seed, run, stream])).random(n)


def test_doubles_equal_numpys_generator():
    rng = np.random.default_rng(5)
    for trial in range(400):
        seed = [int(rng.integers(0, 2**32)), trial % 4, int(rng.integers(0, 2**63)),
                2**70 + trial][trial % 4]  # one, two and three entropy words
        run = [int(rng.integers(0, 2**31 - 1)), trial, int(rng.integers(2**32, 2**63))][trial % 3]
        stream = trial % 5 if trial % 7 else 2**40 + trial
        assert np.array_equal(doubles(seed, [run], stream, 9)[0], _numpy(seed, run, stream, 9))


def test_doubles_of_a_batch_are_each_runs_own():
    runs = [0, 2**33, 5, 2**40 + 7, 2**31 - 2, 5]
    got = doubles(9, runs, 2, 30)
    assert np.array_equal(got, np.array([_numpy(9, r, 2, 30) for r in runs]))
    assert doubles(0, [], 1, 3).shape == (0, 3)
    with pytest.raises(ValueError, match="expected integers >= 0"):
        doubles(0, [-1], 0, 1)


def _sample_runs_by_generator(scenario, runs, seed):
    """The draws as each run's own Generators give them (the loop sample_runs replaced)."""
    cfg = montecarlo_config(scenario)
    delta0 = cfg.uncertainty.delta if cfg.uncertainty.delta is not None else scenario.uncertainty.delta
    delta = {k: cfg.uncertainty.deltas.get(k, delta0) for k in UNCERTAIN_FIELDS}
    s_lo, s_hi = cfg.disturbance.bounds("scale")
    h_lo, h_hi = cfg.disturbance.bounds("shift")
    base = np.asarray(scenario.initial.state, dtype=float)
    ini = cfg.initial
    factors = {k: np.empty(len(runs)) for k in UNCERTAIN_FIELDS}
    scale, shift, x0 = np.empty((len(runs), 6)), np.empty((len(runs), 6)), np.empty((len(runs), 12))
    for b, i in enumerate(runs):
        for k, f in sample_uncertainty(delta, 1, run_generator(seed, i, "uncertainty")).items():
            factors[k][b] = f[0]
        u = run_generator(seed, i, "disturbance").random(12)
        scale[b] = s_lo + (s_hi - s_lo) * u[:6]
        shift[b] = h_lo + (h_hi - h_lo) * u[6:]
        g = run_generator(seed, i, "initial")
        if ini.std is not None:
            x0[b] = base + np.asarray(ini.std) * g.standard_normal(12)
        else:
            hw = np.zeros(12) if ini.half_width is None else np.asarray(ini.half_width)
            x0[b] = base + hw * (2.0 * g.random(12) - 1.0)
    return factors, scale, shift, x0


def _scenarios():
    yield from ((t, load_task(t, "quadsmc")) for t in TASKS)
    for name in ("hover", "montecarlo", "paper-rotors", "tuning"):
        yield name, load_scenario(name)


@pytest.mark.parametrize("name,scenario", list(_scenarios()), ids=lambda v: v if isinstance(v, str) else "")
def test_sample_runs_equals_each_runs_generators(name, scenario):
    runs = [0, 1, 7, 1000, 123456, 2**31 - 2]
    for seed in (0, 3, 2**40):
        d = sample_runs(scenario, runs, seed=seed)
        factors, scale, shift, x0 = _sample_runs_by_generator(scenario, runs, seed)
        assert all(np.array_equal(d.factors[k], factors[k]) for k in UNCERTAIN_FIELDS), name
        assert np.array_equal(d.scale, scale) and np.array_equal(d.shift, shift), name
        assert np.array_equal(d.x0, x0), name


def test_sample_runs_with_normal_initial_states():
    sc = load_scenario("hover")
    sc = sc.model_copy(update={"montecarlo": {**sc.montecarlo, "initial": {"std": [0.1] * 12}}})
    assert montecarlo_config(sc).initial.std is not None
    d = sample_runs(sc, [4, 2, 9], seed=1)
    assert np.array_equal(d.x0, _sample_runs_by_generator(sc, [4, 2, 9], 1)[3])


def test_sample_runs_validates_the_deltas():
    sc = load_scenario("hover")
    sc = sc.model_copy(update={"uncertainty": sc.uncertainty.model_copy(update={"delta": 1.5})})
    with pytest.raises(ValueError, match="expected a number in \\[0, 1\\)"):
        sample_runs(sc, [0], seed=0)
