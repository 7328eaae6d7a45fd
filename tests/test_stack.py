"""ControllerStack: gain sets of one law flown as one batch give, block by block, the bits
each gives flown alone (members are independent), on both loops."""

from typing import NamedTuple

import numpy as np
import pytest

from compiled_cases import _assert_identical
from quadsmc import simulate
from quadsmc.controllers import make_controller
from quadsmc.controllers.compiled import CompiledFormError, stack_records
from quadsmc.controllers.stack import ControllerStack
from quadsmc.simulation.compiled import ENV_COMPILED
from quadsmc.simulation.loop import build_controller
from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS, load_task
from quadsmc.studies.benchmark_tuning import tuning_problem


def _task(duration=0.6):
    sc = load_task("step", "quadsmc", quick=True)  # rotor limits and motor lag
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration})})


def _candidates(controller, sc, zs):
    p = tuning_problem(controller, "quadsmc", [sc], 1)
    return [build_controller(p.scenario(sc, np.full(len(p.names), z)), controller) for z in zs]


def _member(res, lo, hi):
    from dataclasses import replace

    sl = slice(lo, hi)
    return replace(res, x=res.x[sl], u=res.u[sl], u_cmd=res.u_cmd[sl],
                   infeasible=res.infeasible[sl], saturated=res.saturated[sl],
                   diverged=res.diverged[sl], diverged_at=res.diverged_at[sl],
                   diverged_reason=res.diverged_reason[sl],
                   signals={k: v[sl] for k, v in res.signals.items()},
                   status="finished" if not res.diverged[sl].any() else res.status,
                   message="ran to the end" if not res.diverged[sl].any() else res.message)


@pytest.mark.parametrize("mode", ["1", "0"])
@pytest.mark.parametrize("controller", DEFAULT_CONTROLLERS)
def test_a_stack_flies_each_block_as_its_controller_alone(monkeypatch, controller, mode):
    monkeypatch.setenv(ENV_COMPILED, mode)
    sc = _task()
    rng = np.random.default_rng(7)
    x0 = np.asarray(sc.initial.state) + 0.05 * rng.standard_normal((4, 12)) * \
        np.r_[np.ones(6), np.zeros(6)]
    params = sc.nominal_params()
    zs, sizes = (0.0, 0.4, -0.3), (2, 1, 1)
    ctrls = _candidates(controller, sc, zs)
    stacked = simulate(sc, ControllerStack(_candidates(controller, sc, zs), sizes), batch=4,
                       x0=x0, params=params, log_signals=True)
    lo = 0
    for c, n in zip(ctrls, sizes):
        alone = simulate(sc, c, batch=n, x0=x0[lo:lo + n], params=params, log_signals=True)
        _assert_identical(_member(stacked, lo, lo + n), alone)
        lo += n


def test_the_compiled_stack_joins_only_what_differs():
    sc = _task()
    ctrls = _candidates("se3", sc, (0.0, 0.5))
    form = ControllerStack(ctrls, (3, 2)).compiled_form(5)
    G = form.gains.G
    assert G.shape[0] == 5 and np.array_equal(G[0], G[2]) and not np.array_equal(G[2], G[3])
    alone = ControllerStack(_candidates("se3", sc, (0.0, 0.0)), (3, 2)).compiled_form(5)
    assert alone.gains.G.shape[0] == 1  # equal gains stay one shared row


def test_mpc_pos_candidates_stack_with_their_weights_cache_per_member():
    """mpc-pos+indi's candidates differ in q_pos, q_vel, hence in the whole Riccati cache:
    joined one row per member, the rest (model, R, ρ, bounds) shared."""
    sc = _task()
    ctrls = _candidates("mpc-pos+indi", sc, (0.0, 0.5, -0.4))
    pos = ControllerStack(ctrls, (2, 1, 3)).compiled_form(6).gains.pos
    alone = [c.position.cache for c in ctrls]
    for field in ("Q", "Kinf", "Pinf", "C1", "C2"):
        rows = getattr(pos, field)
        assert rows.shape[0] == 6
        for i, lo in enumerate((0, 2, 3)):
            assert np.array_equal(rows[lo], getattr(alone[i], field))
    assert pos.A.shape == alone[0].A.shape and pos.B.shape == alone[0].B.shape


@pytest.mark.parametrize("mode", ["1", "0"])
def test_a_stack_reports_each_controllers_unconverged_solves(monkeypatch, mode):
    """What a controller's config reads from its state (mpc-pos's count of solves stopped at
    max_iter) is its own block's after a stacked run, on both loops."""
    monkeypatch.setenv(ENV_COMPILED, mode)
    sc = _task(1.0)
    p = sc.nominal_params()
    mk = lambda q: make_controller("mpc-pos+indi", p, sc.simulation.control_dt,  # noqa: E731
                                   position_gains={"max_iter": 2, "q_pos": q})
    qs, sizes = (5.0, 40.0), (2, 1)
    stacked = simulate(sc, ControllerStack([mk(q) for q in qs], sizes), batch=3, params=p)
    got = [c["position"]["unconverged_solves"] for c in stacked.meta["controller"]["controllers"]]
    want = [simulate(sc, mk(q), batch=n, params=p).meta["controller"]["position"]
            ["unconverged_solves"] for q, n in zip(qs, sizes)]
    assert got == want and min(min(w) for w in want) > 0


class _Rec(NamedTuple):
    k: np.ndarray
    c: float
    per_member = ("k",)


def test_stacking_a_gain_that_is_not_per_member_names_it():
    recs = [_Rec(np.ones((1, 2)), 1.0), _Rec(np.ones((1, 2)), 2.0)]
    with pytest.raises(CompiledFormError, match=r"_Rec\.c differs .* per_member"):
        stack_records(recs, [1, 1], state=False)


def test_stack_input_is_checked():
    sc = _task()
    a, = _candidates("se3", sc, (0.0,))
    b, = _candidates("pid", sc, (0.0,))
    with pytest.raises(ValueError, match="expected the stack's law 'se3'"):
        ControllerStack([a, b], [1, 1])
    with pytest.raises(ValueError, match="sizes"):
        ControllerStack([a], [0])
    with pytest.raises(ValueError, match="expected the stack's 2 members"):
        ControllerStack([a, a], [1, 1]).init(3)
