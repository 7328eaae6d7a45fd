"""Equations written once (issue 16): the shared implementations reproduce what each place
computed before, to the last bit or, where the order of operations changed, to 1e-12."""

import numpy as np

from quadsmc import load_scenario
from quadsmc.studies.campaign import run_generator, sample_runs
from quadsmc.model.vehicles import UNCERTAIN_FIELDS


def test_campaign_uncertainty_draws_match_the_closed_form():
    """The campaign draws its factors through sample_uncertainty; the formula it used before,
    1 − Δ + 2Δu on the run's own stream, agrees to rounding (uniform computes lo + (hi − lo)u)."""
    sc = load_scenario("montecarlo")
    d = sample_runs(sc, range(16), seed=3)
    delta = sc.uncertainty.delta
    for b in range(16):
        u = run_generator(3, b, "uncertainty").random(len(UNCERTAIN_FIELDS))
        deltas = np.array([d_ for d_ in _deltas(sc, delta)])
        old = 1.0 - deltas + 2.0 * deltas * u
        new = np.array([d.factors[k][b] for k in UNCERTAIN_FIELDS])
        np.testing.assert_allclose(new, old, rtol=1e-12, atol=0)


def _deltas(sc, delta0):
    from quadsmc.studies.campaign import montecarlo_config

    cfg = montecarlo_config(sc)
    d0 = cfg.uncertainty.delta if cfg.uncertainty.delta is not None else delta0
    return [cfg.uncertainty.deltas.get(k, d0) for k in UNCERTAIN_FIELDS]
