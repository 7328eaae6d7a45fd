"""One fair tuning procedure for every controller (SPEC §9: "one documented, equal-effort
procedure for all controllers").

- **Optimizer**: SciPy's :func:`~scipy.optimize.differential_evolution` (``best1bin``,
  deferred updating, no polishing), a fixed population of :data:`POPULATION` candidates whose
  first member is the controller's default gains, the rest a Latin hypercube; the budget is
  the number of closed-loop simulations, ``POPULATION × generations``, the same for every
  controller.
- **Search box**: each tuned gain g is ``g0 · 10^z`` with g0 its default (a number, or a
  per-channel vector whose ratios are kept) and ``z ∈ [−1, 1]``: one decade either way, the
  same relative width for every gain of every controller. Tuned: every loop gain and
  adaptation rate (:data:`SEARCH`); structural constants (σ, p, q, τ, μ, boundary layers,
  network centres and widths, floors) keep their defaults.
- **Loop under test**: attitude candidates fly under ``nn-bftsmc`` with the paper's gains,
  position candidates over ``nn-fismc`` with the paper's gains (SPEC §10's comparisons);
  ``se3`` and ``pid`` are tuned as whole vehicles.
- **Cost** (:func:`tracking_cost`): time-weighted mean absolute error of the tracked channels
  + a small input-effort term + penalties for infeasible or tilt-limited steps and for
  divergence.
- **Scenario**: ``quadsmc/scenarios/tuning.toml``, not an evaluation scenario.

A population is one call of the batched simulator when the candidate controller accepts
per-member gains (``member_gains = True``: the baselines, NN-FISMC and NN-BFTSMC, see
:mod:`quadsmc.controllers._member`); otherwise (the PID halves and ``pid``) each candidate is
its own batch of one. Both give the same costs (tests/test_tuning.py); only the wall time
differs.
"""

from __future__ import annotations

import dataclasses
import time
import tomllib
from pathlib import Path

import numpy as np

from quadsmc.controllers.facts import FactTable

__all__ = ["SEARCH", "PARTNERS", "POPULATION", "BOX_DECADES", "TRACKED", "TuningProblem",
           "TuneResult", "BoxSearch", "box_search", "tuning_problem", "tracking_cost", "evaluate",
           "tune", "write_gains", "gains_file_text", "read_record"]

#: Candidates per generation (DE population size), the same for every controller.
POPULATION = 12
#: Half-width of every search box in decades: g ∈ [g0/10, 10·g0].
BOX_DECADES = 1.0

#: Gains tuned per controller: ``name -> (kind, gain names)``, each registered class's
#: ``tunable`` (``pid`` names its halves' gains, ``"position.omega"``); a read-only view of the
#: registry, so a registered law with a ``tunable`` is tuned like the built-ins.
SEARCH = FactTable(lambda f: (f.kind, tuple(f.tunable)) if f.tunable else None)

#: The fixed loop a half is tuned with, at its default (the paper's) gains.
PARTNERS = {"attitude": "nn-bftsmc", "position": "nn-fismc"}

#: Channels whose errors the cost integrates, per kind (roll and pitch against the filtered
#: commands, SPEC §11).
TRACKED = {"attitude": ("z", "phi", "theta", "psi"), "position": ("x", "y"),
           "vehicle": ("x", "y", "z", "psi")}

#: Cost weights (see :func:`tracking_cost`).
EFFORT_WEIGHT = 0.01
LIMIT_WEIGHT = 0.25
DIVERGENCE_PENALTY = 100.0


@dataclasses.dataclass(frozen=True)
class TuningProblem:
    """What is tuned: the candidate, its kind, its partner and the box centres.

    Attributes
    ----------
    controller : str
        The candidate's registered name.
    kind : {"attitude", "position", "vehicle"}
    partner : str or None
        The fixed other half (None for a vehicle controller).
    names : tuple of str
        Tuned gains (``"position.omega"`` for a nested gain of ``pid``).
    centers : tuple
        Default value g0 of each tuned gain (number or per-channel tuple).
    """

    controller: str
    kind: str
    partner: str | None
    names: tuple
    centers: tuple

    @property
    def pairing(self) -> str:
        """The name :func:`~quadsmc.controllers.make_controller` builds."""
        if self.kind == "attitude":
            return f"{self.partner}+{self.controller}"
        if self.kind == "position":
            return f"{self.controller}+{self.partner}"
        return self.controller

    def gains(self, z) -> dict:
        """Gains for log-multipliers ``z``: shape ``(n,)`` → one set, ``(S, n)`` → per member.

        Per-member values have shape ``(S, n_ch)`` (``(S, 1)`` for a scalar default).
        """
        z = np.asarray(z, dtype=float)
        out: dict = {}
        for j, (name, g0) in enumerate(zip(self.names, self.centers)):
            g0 = np.asarray(g0, dtype=float)
            mult = 10.0 ** z[..., j]
            if z.ndim == 2:
                value = mult[:, None] * np.atleast_1d(g0)[None, :]
            else:
                value = mult * g0
            value = value.tolist()
            head, _, leaf = name.rpartition(".")
            (out.setdefault(head, {}) if head else out)[leaf] = value
        return out


def tuning_problem(controller: str) -> TuningProblem:
    """The :class:`TuningProblem` of a registered controller (a key of :data:`SEARCH`).

    Examples
    --------
    >>> p = tuning_problem("fsmc")
    >>> p.pairing, p.names
    ('nn-bftsmc+fsmc', ('lam', 'Lam', 'eta', 'k'))
    """
    from quadsmc.controllers import Cascade, make_controller
    from quadsmc.model.vehicles import preset

    if controller not in SEARCH:
        raise ValueError(f"controller = {controller!r}: expected one of {', '.join(SEARCH)}")
    kind, names = SEARCH[controller]
    partner = PARTNERS.get(kind)
    probe = TuningProblem(controller, kind, partner, names, ())
    ctrl = make_controller(probe.pairing, preset("labbadi"), 1e-3)
    centers = []
    for name in names:
        head, _, leaf = name.rpartition(".")
        part = ctrl
        if isinstance(ctrl, Cascade):
            part = {"attitude": ctrl.attitude, "position": ctrl.position}[head or kind]
        centers.append(getattr(part.gains, leaf))
    return dataclasses.replace(probe, centers=tuple(centers))


def _member_gains(problem: TuningProblem) -> bool:
    from quadsmc.controllers import Cascade, make_controller
    from quadsmc.model.vehicles import preset

    ctrl = make_controller(problem.pairing, preset("labbadi"), 1e-3)
    if isinstance(ctrl, Cascade):
        ctrl = ctrl.attitude if problem.kind == "attitude" else ctrl.position
    return bool(getattr(ctrl, "member_gains", False))


def tracking_cost(res, kind: str) -> np.ndarray:
    """The tuning cost of every member of a run, shape ``(B,)``.

    ``J = Σ_c ITAE_c / (T²/2) + 0.01 · (1/T)∫ Σ_i (Δu_i / s_i)² dt
    + 0.25 · (infeasible fraction + tilt-limited fraction)``; a diverged member costs
    ``100 · (2 − t_div/T)`` instead (worse the earlier it diverged).

    ITAE_c = ∫ t|e_c| dt over the channels :data:`TRACKED` of ``kind`` (metres and radians,
    weight 1 each), with errors against the filtered reference and commands the controller is
    given (``SimResult.errors(against="filtered")``), so a shaped reference is not charged to
    the gains; dividing by ∫ t dt = T²/2 makes it a time-weighted mean |e|, so late
    errors count most. Δu is the input minus the nominal hover input ``[m0 g, 0, 0, 0]``,
    scaled by ``s = [m0 g, m0 g, m0 g, m0 g l]``.

    Parameters
    ----------
    res : SimResult
    kind : {"attitude", "position", "vehicle"}
    """
    t = res.t
    T = t[-1]
    errs = res.errors(against="filtered")  # what the controller is given to track
    itae = sum(np.trapezoid(t * np.abs(errs[c]), t, axis=1) for c in TRACKED[kind])
    track = itae / (0.5 * T * T)
    nominal = res.meta["nominal_params"]
    m0, l0, g = (float(nominal[k]) for k in ("m", "l", "g"))
    scale = np.array([m0 * g, m0 * g, m0 * g, m0 * g * l0])
    du = (res.u - np.array([m0 * g, 0.0, 0.0, 0.0])) / scale
    effort = np.nansum(du * du, axis=(1, 2)) * (t[1] - t[0]) / T
    tl = res.signals.get("tilt_limited")
    limited = res.infeasible.mean(axis=1) + (0.0 if tl is None else np.nanmean(tl, axis=1))
    cost = track + EFFORT_WEIGHT * effort + LIMIT_WEIGHT * limited
    t_div = np.where(res.diverged, res.diverged_at, T)
    return np.where(res.diverged | ~np.isfinite(cost),
                    DIVERGENCE_PENALTY * (2.0 - np.nan_to_num(t_div, nan=0.0) / T), cost)


def _build(problem: TuningProblem, scenario, gains: dict):
    from quadsmc.controllers import make_controller
    from quadsmc.controllers.registry import vehicle_gain_names

    dt_c = scenario.simulation.control_dt
    tilt = float(np.deg2rad(scenario.actuators.tilt_max_deg))
    if problem.kind == "vehicle":
        if "tilt_max" in vehicle_gain_names(problem.controller):  # the tilt limit is a gain
            return make_controller(problem.controller, scenario.nominal_params(), dt_c,
                                   gains={**gains, "tilt_max": tilt})
        return make_controller(problem.controller, scenario.nominal_params(), dt_c, gains=gains,
                               cascade={"tilt_max": tilt})
    key = "attitude_gains" if problem.kind == "attitude" else "position_gains"
    return make_controller(problem.pairing, scenario.nominal_params(), dt_c,
                           cascade={"tilt_max": tilt}, **{key: gains})


def evaluate(problem: TuningProblem, scenario, Z) -> np.ndarray:
    """Costs of the candidates ``Z`` (log-multipliers, shape ``(S, n)``), shape ``(S,)``.

    One batched simulation of S members when the candidate accepts per-member gains, else S
    simulations of one member each.
    """
    from quadsmc.simulation.loop import simulate

    Z = np.atleast_2d(np.asarray(Z, dtype=float))
    signals = ("att_ref", "tilt_limited")
    if _member_gains(problem):
        ctrl = _build(problem, scenario, problem.gains(Z))
        res = simulate(scenario, ctrl, batch=len(Z), log_signals=signals)
        return tracking_cost(res, problem.kind)
    out = np.empty(len(Z))
    for i, z in enumerate(Z):
        res = simulate(scenario, _build(problem, scenario, problem.gains(z)), log_signals=signals)
        out[i] = tracking_cost(res, problem.kind)[0]
    return out


@dataclasses.dataclass
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    problem : TuningProblem
    gains : dict
        The best gains (plain lists and numbers).
    z : ndarray, shape (n,)
        Their log-multipliers.
    cost, start_cost : float
        Cost of the best gains and of the defaults (the first candidate).
    evaluations : int
        Closed-loop simulations run.
    budget, seed : int
    wall_time : float
        s.
    history : list of float
        Best cost after each generation.
    scenario : str
    """

    problem: TuningProblem
    gains: dict
    z: np.ndarray
    cost: float
    start_cost: float
    evaluations: int
    budget: int
    seed: int
    wall_time: float
    history: list
    scenario: str


def tune(scenario, controller: str, *, budget: int = 96, seed: int = 0,
         population: int = POPULATION, progress=None) -> TuneResult:
    """Tune ``controller`` on ``scenario`` with the fair procedure of this module.

    Parameters
    ----------
    scenario : Scenario
        The tuning scenario (e.g. ``load_scenario("tuning")``); its horizon is the run length.
    controller : str
        A key of :data:`SEARCH`.
    budget : int
        Closed-loop simulations: ``population × generations`` (rounded down to whole
        generations, at least one).
    seed : int
        Seeds the initial Latin hypercube and the DE mutations.
    population : int
        Candidates per generation (≥ 5), default :data:`POPULATION`.
    progress : callable, optional
        ``progress(evaluations, budget, best_cost)`` after each generation.

    Returns
    -------
    TuneResult

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> sc = load_scenario("tuning")
    >>> short = sc.model_copy(update={"simulation": sc.simulation.model_copy(
    ...     update={"duration": 0.2})})
    >>> r = tune(short, "fsmc", budget=10, population=5)
    >>> r.evaluations, r.cost <= r.start_cost
    (10, True)
    """
    problem = tuning_problem(controller)
    t0 = time.perf_counter()
    found = box_search(lambda Z: evaluate(problem, scenario, Z), len(problem.names),
                       budget=budget, seed=seed, population=population, progress=progress)
    return TuneResult(problem=problem, gains=problem.gains(found.z), z=found.z,
                      cost=found.cost, start_cost=found.start_cost,
                      evaluations=found.evaluations, budget=int(budget), seed=int(seed),
                      wall_time=time.perf_counter() - t0, history=found.history,
                      scenario=scenario.name)


@dataclasses.dataclass
class BoxSearch:
    """The outcome of :func:`box_search`.

    Attributes
    ----------
    z : ndarray, shape (n,)
        Best log-multipliers found.
    cost, start_cost : float
        Their cost and the cost of ``z = 0`` (the defaults, the first candidate).
    evaluations : int
        Candidates evaluated.
    history : list of float
        Best cost after each generation.
    """

    z: np.ndarray
    cost: float
    start_cost: float
    evaluations: int
    history: list


def box_search(cost, n: int, *, budget: int, seed: int = 0, population: int = POPULATION,
               progress=None) -> BoxSearch:
    """The optimizer of the fair procedure: differential evolution over the box
    ``z ∈ [−BOX_DECADES, BOX_DECADES]^n`` of log10 gain multipliers.

    SciPy's :func:`~scipy.optimize.differential_evolution` (``best1bin``, deferred updating,
    no polishing, ``tol = 0`` so it runs every generation), a population of ``population``
    candidates whose first member is ``z = 0`` (the defaults: DE keeps its best, so the result
    is never worse than them), the rest a Latin hypercube.

    Parameters
    ----------
    cost : callable
        ``cost(Z) -> costs``: ``Z`` of shape ``(S, n)``, one generation; returns shape ``(S,)``.
    n : int
        Tuned gains.
    budget : int
        Candidates: ``population × generations`` (rounded down to whole generations, at
        least one).
    seed : int
        Seeds the Latin hypercube and the mutations.
    population : int
        Candidates per generation (≥ 5).
    progress : callable, optional
        ``progress(evaluations, total, best_cost)`` after each generation.

    Examples
    --------
    >>> r = box_search(lambda Z: ((Z - 0.5) ** 2).sum(axis=1), 2, budget=240)
    >>> bool(np.allclose(r.z, 0.5, atol=0.05)), r.evaluations
    (True, 240)
    """
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    if population < 5:
        raise ValueError(f"population = {population!r}: expected at least 5")
    generations = max(1, int(budget) // population)
    rng = np.random.default_rng(seed)
    init = (2.0 * qmc.LatinHypercube(d=n, rng=rng).random(population) - 1.0) * BOX_DECADES
    init[0] = 0.0  # the defaults: DE keeps its best, so tuning never ends worse than them
    state = {"evals": 0, "start": None, "best": np.inf, "history": []}

    def vectorized(Zt):
        costs = np.asarray(cost(np.asarray(Zt).T), dtype=float)
        if state["start"] is None:
            state["start"] = float(costs[0])
        state["evals"] += len(costs)
        state["best"] = min(state["best"], float(np.min(costs)))
        state["history"].append(state["best"])
        if progress is not None:
            progress(state["evals"], generations * population, state["best"])
        return costs

    res = differential_evolution(vectorized, [(-BOX_DECADES, BOX_DECADES)] * n, init=init,
                                 maxiter=generations - 1, tol=0.0, atol=0.0, polish=False,
                                 vectorized=True, updating="deferred", rng=rng)
    return BoxSearch(z=np.asarray(res.x), cost=float(res.fun), start_cost=state["start"],
                     evaluations=state["evals"], history=state["history"])


_RECORD_START = "# --- tuning record (TOML) ---"
_RECORD_END = "# --- end of tuning record ---"


def write_gains(result: TuneResult, path, command: str) -> Path:
    """Write the tuned gains as a TOML fragment that a scenario can ``include``.

    The file holds the gains under ``[controller.attitude]``, ``[controller.position]`` or
    ``[controller.gains]`` (by kind) and, in a comment block, the tuning record: command,
    budget, seed, cost, start cost, evaluations, wall time, scenario, quadsmc version. The
    record is a comment because scenario files reject unknown tables; :func:`read_record`
    parses it back.

    Returns
    -------
    Path
    """
    from quadsmc._version import __version__
    from quadsmc.integrity import atomic_write

    p = result.problem
    table = {"attitude": "attitude", "position": "position", "vehicle": "gains"}[p.kind]
    record = {
        "controller": p.controller, "kind": p.kind, "partner": p.partner or "",
        "command": command, "scenario": result.scenario, "budget": result.budget,
        "seed": result.seed, "evaluations": result.evaluations, "population": POPULATION,
        "cost": result.cost, "start_cost": result.start_cost,
        "wall_time_s": round(result.wall_time, 1), "box_decades": BOX_DECADES,
        "log10_multipliers": dict(zip(p.names, np.round(result.z, 4).tolist())),
        "quadsmc_version": __version__}
    gains = {k: _rounded(v) for k, v in result.gains.items()}
    header = [f"Tuned gains of {p.controller} ({p.kind}"
              + (f", tuned with {p.partner} at its paper gains" if p.partner else "") + ").",
              f"Produced by: {command}",
              "Procedure: quadsmc.studies.tuning, docs/tuning.md. Include from a scenario with",
              f'  include = ["../gains/{Path(path).name}"]   (path relative to the scenario)']
    text = gains_file_text(header, record, {table: gains})
    return atomic_write(Path(path), lambda tmp: tmp.write_text(text))


def gains_file_text(header, record: dict, controller: dict) -> str:
    """The text of a gains file: ``header`` lines as comments, the tuning ``record`` in a
    comment block (:func:`read_record` parses it back) and the ``[controller]`` tables.

    Examples
    --------
    >>> text = gains_file_text(["Example."], {"budget": 12}, {"gains": {"kx": 2.0}})
    >>> import tomllib; tomllib.loads(text)
    {'controller': {'gains': {'kx': 2.0}}}
    """
    import tomli_w

    lines = [f"# {h}" for h in header] + [_RECORD_START]
    lines += ["# " + ln if ln else "#" for ln in tomli_w.dumps({"tuning": record}).splitlines()]
    lines += [_RECORD_END, "", tomli_w.dumps({"controller": controller})]
    return "\n".join(lines)


def _rounded(v):
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_rounded(x) for x in v]
    return float(f"{v:.5g}")


def read_record(path) -> dict:
    """The ``[tuning]`` record of a gains file written by :func:`write_gains`.

    Examples
    --------
    >>> from importlib import resources
    >>> rec = read_record(resources.files("quadsmc") / "gains" / "fsmc.toml")
    >>> rec["controller"], rec["budget"] > 0
    ('fsmc', True)
    """
    text = Path(str(path)).read_text()
    try:
        block = text.split(_RECORD_START, 1)[1].split(_RECORD_END, 1)[0]
    except IndexError:
        raise ValueError(f"{path}: no tuning record; expected a file written by quadsmc tune") from None
    body = "\n".join(ln[2:] if ln.startswith("# ") else ln.lstrip("#") for ln in block.splitlines())
    return tomllib.loads(body)["tuning"]
