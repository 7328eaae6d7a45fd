"""The estimator ablation: variants do what they say; the oracle meets SPEC §7.

- oracle NN-FISMC (F̂, ĝ = the truth of SPEC §14.3): Ṡ = −ηS, S_k = S_0 (1 − η dt)^k (§7);
- frozen: F̂ ≡ 0 and ĝ ≡ ĝ0; the oracle's logged estimate is the logged truth (R² ≈ 1);
- for the position laws ``nominal`` is ``frozen`` (their laws contain f2,0);
- the claim rule on hand-made tables; the CLI flag writes the files.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from quadsmc import load_scenario, simulate
from quadsmc.studies.ablation import (ablation_controller, ablation_markdown, estimator_claim,
                              run_ablation)

DT = 1e-3


def short(duration, name="paper-shaped"):
    sc = load_scenario(name)
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration})})


def test_oracle_reproduces_the_sliding_decay_of_spec_7():
    """The ablation's oracle (truth.py) gives Ṡ = −ηS: S decays at η on z and ψ, and its S is
    that of the independent oracle of tests/test_nn_controllers.py (subsystem_terms)."""
    from test_nn_controllers import OracleFISMC

    from quadsmc.controllers import NNBFTSMC, Cascade

    sc = short(0.4)
    ctrl = ablation_controller("nn-fismc", "oracle", sc)
    S = simulate(sc, ctrl, log_signals=True).signals["att.S"][0]
    t = np.arange(S.shape[0]) * DT
    m = t < 0.25
    for c in (0, 3):
        rate = -np.polyfit(t[m], np.log(np.abs(S[m, c])), 1)[0]
        assert rate == pytest.approx(ctrl.attitude.g_arr["eta"][0, c], rel=0.02)
    nominal = sc.nominal_params()
    other = OracleFISMC(nominal, DT, true_params=sc.true_params(),
                        disturbance=sc.disturbance.disturbance())
    S2 = simulate(sc, Cascade(NNBFTSMC(nominal, DT), other, tilt_max=ctrl.gains.tilt_max),
                  log_signals=True).signals["att.S"][0]
    np.testing.assert_allclose(S, S2, rtol=1e-9, atol=1e-9 * np.abs(S).max())


def test_frozen_and_oracle_estimates():
    sc = short(2.6)
    frozen = simulate(sc, ablation_controller("nn-fismc", "frozen", sc))
    assert np.all(frozen.signals["att.F_hat"][0] == 0.0)
    p = sc.nominal_params()
    x = frozen.x[0, :-1]
    np.testing.assert_allclose(frozen.signals["att.g_hat"][0, :, 0],
                               np.cos(x[:, 3]) * np.cos(x[:, 4]) / p.m, rtol=1e-12)
    np.testing.assert_allclose(frozen.signals["att.g_hat"][0, :, 1], p.l / p.Ix, rtol=1e-12)
    oracle = simulate(sc, ablation_controller("nn-fismc", "oracle", sc))
    m = oracle.metrics().set_index(["channel", "metric"])["value"]
    for ch in ("F.z", "F.phi", "F.theta", "F.psi", "g.z"):
        assert m[(ch, "est_r2")] > 0.99, ch
    pos = simulate(sc, ablation_controller("nn-pd-smc", "oracle", sc))
    m = pos.metrics().set_index(["channel", "metric"])["value"]
    assert m[("D.x", "est_r2")] > 0.99 and m[("D.y", "est_r2")] > 0.99


def test_position_nominal_is_frozen():
    sc = short(0.5)
    a = simulate(sc, ablation_controller("nn-bftsmc", "frozen", sc))
    b = simulate(sc, ablation_controller("nn-bftsmc", "nominal", sc))
    np.testing.assert_array_equal(a.u, b.u)


def _table(pub, frozen, diverged=(0.0, 0.0)):
    rows = []
    for v, vals, d in (("published", pub, diverged[0]), ("frozen", frozen, diverged[1])):
        for ch, val in zip(("x", "y"), vals):
            rows.append(dict(law="nn-bftsmc", variant=v, scenario="s", channel=ch, metric="rmse",
                             value=val))
        rows.append(dict(law="nn-bftsmc", variant=v, scenario="s", channel="all",
                         metric="diverged", value=d))
    return pd.DataFrame(rows)


@pytest.mark.parametrize("pub,frozen,div,verdict", [
    ((0.9, 0.9), (1.0, 1.0), (0, 0), "holds"),
    ((0.95, 0.95), (1.0, 1.0), (0, 0), "holds"),      # exactly on the threshold
    ((0.5, 1.5), (1.0, 1.0), (0, 0), "does not hold"),  # mean ratio 1.0
    ((1.0, 1.0), (1.0, 1.0), (0, 1), "holds"),
    ((1.0, 1.0), (1.0, 1.0), (1, 0), "does not hold"),
    ((1.0, 1.0), (1.0, 1.0), (1, 1), "not decidable"),
    ((math.nan, 1.0), (1.0, 1.0), (0, 0), "not decidable"),
])
def test_claim_rule(pub, frozen, div, verdict):
    assert estimator_claim(_table(pub, frozen, div), "nn-bftsmc", "s").verdict == verdict


def test_run_ablation_and_markdown():
    res = run_ablation([short(2.5)], laws=("nn-pd-smc",))
    assert set(res.metrics["variant"]) == {"published", "frozen", "nominal", "oracle"}
    assert len(res.claims) == 1 and res.claims[0].verdict in ("holds", "does not hold")
    md = ablation_markdown(res)
    assert "the neural estimator improves tracking (NN-PD-SMC)" in md
    assert "| oracle |" in md


def test_bad_names():
    with pytest.raises(ValueError, match="law"):
        ablation_controller("fsmc", "frozen", short(0.1))
    with pytest.raises(ValueError, match="variant"):
        ablation_controller("nn-fismc", "random", short(0.1))
