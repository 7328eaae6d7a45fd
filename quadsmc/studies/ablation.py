"""What the neural estimators buy: the ablation (SPEC §7–§9, §14.3).

Each NN controller (:data:`ABLATED`: NN-FISMC under the NN-BFTSMC outer loop; NN-BFTSMC and
NN-PD-SMC over the NN-FISMC inner loop, the pairings of SPEC §10) flies every scenario in
four variants (:data:`ABLATION_VARIANTS`), its partner as published:

- ``published``: the controller as published (paper gains, or the tuned files);
- ``frozen``: its networks frozen at zero (adaptation rates 0): F̂ = 0, ĝ = ĝ0, D̂ = 0;
- ``nominal``: no networks, the nominal model as feed-forward: NN-FISMC with
  ``feedforward = "nominal"`` (F̂ = F0); the position laws already contain the nominal
  drift f2,0, so for them ``nominal`` is ``frozen`` (the table says so);
- ``oracle``: the estimates replaced by the truth of :mod:`quadsmc.model.truth` from the true
  plant — the ceiling any estimator could reach (:class:`OracleNNFISMC`,
  :class:`OracleNNBFTSMC`, :class:`OracleNNPDSMC`).

:func:`run_ablation` returns the long metrics table of every run and the claim
"the neural estimator improves tracking" per controller and scenario, decided by
:func:`estimator_claim`'s stated rule; :func:`ablation_markdown` writes the tables.
``quadsmc paper --ablation`` runs it beside the study. ``docs/estimation.md`` has the numbers.

Examples
--------
>>> from quadsmc.scenario.files import load_scenario
>>> ctrl = ablation_controller("nn-fismc", "frozen", load_scenario("paper-shaped"))
>>> ctrl.name, ctrl.attitude.gains.xi1, ctrl.attitude.gains.xi2
('nn-bftsmc+nn-fismc', 0.0, 0.0)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from quadsmc.controllers.nn_bftsmc import NNBFTSMC
from quadsmc.controllers.nn_fismc import NNFISMC
from quadsmc.controllers.nn_pd_smc import NNPDSMC
from quadsmc.model.plant import rotor_spin, unmix
from quadsmc.model.truth import estimator_truth

__all__ = ["ABLATED", "ABLATION_VARIANTS", "IMPROVES_RATIO", "OracleNNFISMC", "OracleNNBFTSMC",
           "OracleNNPDSMC", "AblationResult", "ablation_controller", "run_ablation",
           "estimator_claim", "ablation_tables", "ablation_markdown", "write_ablation",
           "adaptation_sweep"]

#: Ablated law → (its kind, the pairing it flies in).
ABLATED = {"nn-fismc": ("attitude", "nn-bftsmc+nn-fismc"),
           "nn-bftsmc": ("position", "nn-bftsmc+nn-fismc"),
           "nn-pd-smc": ("position", "nn-pd-smc+nn-fismc")}
#: The four variants, in table order.
ABLATION_VARIANTS = ("published", "frozen", "nominal", "oracle")
#: The claim's threshold: the networks improve tracking when the published law's RMSE is on
#: average (over its channels) at most this fraction of the frozen law's.
IMPROVES_RATIO = 0.95

_CHANNELS = {"attitude": ("z", "phi", "theta", "psi"), "position": ("x", "y")}
_RATES = {"nn-fismc": ("xi1", "xi2"), "nn-bftsmc": ("xi3",), "nn-pd-smc": ("xi",)}
_ESTIMATES = {"nn-fismc": ("F", "g"), "nn-bftsmc": ("D",), "nn-pd-smc": ("D",)}


class _TruthOracle:
    """The truth of :func:`quadsmc.model.truth.estimator_truth` handed to a controller as its estimate.

    The disturbance is taken at mid-step (under the zero-order hold the plant feels its
    step average, so the residual is O(dt²)), Ω_r from the previous command through the true
    mixer (the applied speeds of this step are not known before the command). Everything
    else is exact: true parameters, the measured state.
    """

    def _oracle_init(self, true_params, disturbance):
        self.true_params, self.disturbance = true_params, disturbance
        self._P_true = np.ascontiguousarray(true_params.packed)

    def _truth(self, t, x, u):
        batch = x.shape[0]
        if self.true_params.has_rotors:
            omega_r = rotor_spin(np.sqrt(np.maximum(unmix(u, self.true_params), 0.0)))
        else:
            omega_r = np.zeros(batch)
        d = self.disturbance.evaluate(np.array([t + 0.5 * self.dt]), batch)[0]
        return estimator_truth(x, u, omega_r, d, self._P_true, self.params.packed[:1])


class OracleNNFISMC(_TruthOracle, NNFISMC):
    """NN-FISMC with F̂, ĝ = the true F, g (SPEC §14.3); its networks still adapt, unused.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters.
    dt : float
    true_params : QuadParams
        The plant's parameters.
    disturbance : object with ``evaluate(times, batch)``
        The plant's disturbance.
    **gains
        :class:`~quadsmc.controllers.nn_fismc.NNFISMCGains` fields.
    """

    name = "nn-fismc"

    def __init__(self, params, dt, *, true_params, disturbance, **gains):
        self._oracle_init(true_params, disturbance)
        super().__init__(params, dt, **gains)

    def _estimates(self, t, x, sl, state):
        tr = self._truth(t, x, state.u_prev)
        return tr["truth.F"][:, sl], tr["truth.g"][:, sl]


class _PositionOracle(_TruthOracle):
    def step(self, t, x, ref, u1, state):
        self._u1 = np.asarray(u1, dtype=float)
        return super().step(t, x, ref, u1, state)

    def _estimate(self, t, x, state):
        u = np.zeros((x.shape[0], 4))
        u[:, 0] = self._u1
        return self._truth(t, x, u)["truth.D"]


class OracleNNBFTSMC(_PositionOracle, NNBFTSMC):
    """NN-BFTSMC with Ŵᵀβ = the true lumped disturbance D (SPEC §14.3), u1 this step's."""

    name = "nn-bftsmc"

    def __init__(self, params, dt, *, true_params, disturbance, **gains):
        self._oracle_init(true_params, disturbance)
        super().__init__(params, dt, **gains)


class OracleNNPDSMC(_PositionOracle, NNPDSMC):
    """NN-PD-SMC with Ŵᵀβ = the true lumped disturbance D (SPEC §14.3)."""

    name = "nn-pd-smc"

    def __init__(self, params, dt, *, true_params, disturbance, **gains):
        self._oracle_init(true_params, disturbance)
        super().__init__(params, dt, **gains)


_ORACLES = {"nn-fismc": OracleNNFISMC, "nn-bftsmc": OracleNNBFTSMC, "nn-pd-smc": OracleNNPDSMC}


def ablation_controller(law: str, variant: str, scenario, *, gains: dict | None = None):
    """The cascade that flies ``law`` in ``variant`` on ``scenario`` (partner as published).

    Parameters
    ----------
    law : str
        A key of :data:`ABLATED`.
    variant : str
        One of :data:`ABLATION_VARIANTS`.
    scenario : Scenario
        Its nominal vehicle, control step, tilt limit and (oracle) true plant and disturbance.
    gains : dict, optional
        ``{"position": {...}, "attitude": {...}}`` of the pairing (default: the controllers'
        defaults, i.e. the paper's gains).

    Raises
    ------
    ValueError
        Unknown law or variant.
    """
    from quadsmc.studies.paper_setup import _with_controller
    from quadsmc.simulation.loop import build_controller

    if law not in ABLATED:
        raise ValueError(f"law = {law!r}: expected one of {', '.join(ABLATED)}")
    if variant not in ABLATION_VARIANTS:
        raise ValueError(f"variant = {variant!r}: expected one of {', '.join(ABLATION_VARIANTS)}")
    kind, pairing = ABLATED[law]
    g = {"position": dict((gains or {}).get("position", {})),
         "attitude": dict((gains or {}).get("attitude", {}))}
    if variant in ("frozen", "nominal"):
        g[kind].update({r: 0.0 for r in _RATES[law]})
    if variant == "nominal" and law == "nn-fismc":
        g[kind]["feedforward"] = "nominal"
    ctrl = build_controller(_with_controller(scenario, pairing, g))
    if variant == "oracle":
        part = _ORACLES[law](scenario.nominal_params(), ctrl.dt,
                             true_params=scenario.true_params(
                                 1, np.random.default_rng(scenario.simulation.seed)),
                             disturbance=scenario.disturbance.disturbance(), **g[kind])
        setattr(ctrl, kind, part)
    return ctrl


@dataclasses.dataclass
class AblationResult:
    """What :func:`run_ablation` produced.

    Attributes
    ----------
    metrics : pandas.DataFrame
        Long table with columns ``law, variant, scenario, controller, channel, metric, value``.
    claims : list of ClaimResult
        "the neural estimator improves tracking", one per law and scenario.
    results : dict
        ``(law, variant, scenario) → SimResult`` (signals kept: the estimates and truths).
    """

    metrics: object
    claims: list
    results: dict


def run_ablation(scenarios=None, *, laws: Sequence[str] = tuple(ABLATED),
                 variants: Sequence[str] = ABLATION_VARIANTS, duration: float | None = None,
                 gains: str = "paper", progress=None) -> AblationResult:
    """Fly every law of ``laws`` in every variant on every scenario (one run each).

    Parameters
    ----------
    scenarios : sequence of Scenario or str, optional
        Default: the study's three variants (:func:`quadsmc.studies.paper.study_scenarios`).
    laws : sequence of str
        Keys of :data:`ABLATED`.
    variants : sequence of str
        Some of :data:`ABLATION_VARIANTS` (the claim needs ``published`` and ``frozen``).
    duration : float, optional
        Shorten every run, s.
    gains : {"paper", "tuned", "learning"}
        As :func:`quadsmc.studies.paper.gain_sources`.
    progress : callable, optional
        ``progress(done, total)`` after each run.

    Returns
    -------
    AblationResult
    """
    import pandas as pd

    from quadsmc.studies.paper_setup import gain_sources
    from quadsmc.studies.paper_setup import study_scenarios
    from quadsmc.scenario.files import load_scenario
    from quadsmc.simulation.loop import simulate

    if scenarios is None:
        scenarios = study_scenarios(duration)
    else:
        scenarios = [load_scenario(s) if isinstance(s, str) else s for s in scenarios]
        if duration is not None:
            scenarios = [s.model_copy(update={"simulation": s.simulation.model_copy(
                update={"duration": float(duration)})}) for s in scenarios]
    pairings = sorted({ABLATED[law][1] for law in laws})
    per_pairing, _ = gain_sources(gains, pairings)
    frames, results = [], {}
    total, done = len(laws) * len(variants) * len(scenarios), 0
    for law in laws:
        for variant in variants:
            for sc in scenarios:
                ctrl = ablation_controller(law, variant, sc, gains=per_pairing[ABLATED[law][1]])
                res = simulate(sc, ctrl)
                m = res.metrics()
                m.insert(0, "scenario", sc.name)
                m.insert(0, "variant", variant)
                m.insert(0, "law", law)
                frames.append(m)
                declared = res.meta.get("estimates", {})
                keep = set(declared.values()) | set(declared)
                results[(law, variant, sc.name)] = dataclasses.replace(
                    res, signals={k: v for k, v in res.signals.items() if k in keep})
                done += 1
                if progress is not None:
                    progress(done, total)
    metrics = pd.concat(frames, ignore_index=True)
    claims = [estimator_claim(metrics, law, sc.name) for law in laws for sc in scenarios]
    return AblationResult(metrics=metrics, claims=claims, results=results)


def _value(metrics, law, variant, scenario, channel, metric) -> float:
    sel = metrics[(metrics["law"] == law) & (metrics["variant"] == variant)
                  & (metrics["scenario"] == scenario) & (metrics["channel"] == channel)
                  & (metrics["metric"] == metric)]
    return float(sel["value"].iloc[0]) if len(sel) else math.nan


def estimator_claim(metrics, law: str, scenario: str, *, ratio: float = IMPROVES_RATIO):
    """The claim "the neural estimator improves tracking" for one law on one scenario.

    Rule: with r_c = RMSE_published / RMSE_frozen on each of the law's channels
    (z, φ, θ, ψ or x, y), the claim **holds** when mean(r_c) ≤ ``ratio`` (default 0.95: the
    networks take at least 5 % off the tracking error on average), or when only the frozen
    law diverges; it **does not hold** when mean(r_c) > ``ratio`` or only the published law
    diverges; it is **not decidable** when both diverge or a value is missing.

    Returns
    -------
    ClaimResult
    """
    from quadsmc.report.claims import DISPLAY, FAILS, HOLDS, UNDECIDED, ClaimResult

    kind, _ = ABLATED[law]
    chans = _CHANNELS[kind]
    name = DISPLAY.get(law, law)
    rule = (f"mean over {', '.join(chans)} of RMSE(published)/RMSE(networks frozen) ≤ {ratio:g}")
    claim = f"the neural estimator improves tracking ({name})"
    div = {v: _value(metrics, law, v, scenario, "all", "diverged") for v in ("published", "frozen")}
    if div["published"] > 0 or div["frozen"] > 0:
        if div["published"] > 0 and div["frozen"] > 0:
            verdict, reason = UNDECIDED, "both variants diverged"
        elif div["frozen"] > 0:
            verdict, reason = HOLDS, "only the frozen law diverged"
        else:
            verdict, reason = FAILS, "only the published law diverged"
        return ClaimResult(claim, scenario, verdict, "", reason, rule)
    ratios, numbers = [], []
    for ch in chans:
        a = _value(metrics, law, "published", scenario, ch, "rmse")
        b = _value(metrics, law, "frozen", scenario, ch, "rmse")
        ratios.append(a / b if b > 0 else math.nan)
        numbers.append(f"{ch}: {a:.3g} vs {b:.3g} (×{ratios[-1]:.3g})")
    mean = float(np.mean(ratios))
    if not np.isfinite(mean):
        return ClaimResult(claim, scenario, UNDECIDED, "; ".join(numbers), "missing RMSE", rule)
    verdict = HOLDS if mean <= ratio else FAILS
    reason = f"mean ratio {mean:.3g}"
    return ClaimResult(claim, scenario, verdict, "; ".join(numbers), reason, rule)


def ablation_tables(res: AblationResult):
    """Tables ``(title, header, rows)``: per law and scenario, each variant's tracking RMSE,
    its change against ``published`` and the est_r2 of the law's estimates."""
    m = res.metrics
    out = []
    for law in dict.fromkeys(m["law"]):
        kind, pairing = ABLATED[law]
        chans = _CHANNELS[kind]
        est_ch = [f"{q}.{c}" for q in _ESTIMATES[law] for c in chans]
        for sc in dict.fromkeys(m["scenario"]):
            header = (["variant"] + [f"RMSE {c}" for c in chans]
                      + [f"Δ RMSE {c} vs published [%]" for c in chans]
                      + [f"R² {c}" for c in est_ch])
            rows = []
            for v in dict.fromkeys(m["variant"][m["law"] == law]):
                rm = [_value(m, law, v, sc, c, "rmse") for c in chans]
                base = [_value(m, law, "published", sc, c, "rmse") for c in chans]
                r2 = [_value(m, law, v, sc, c, "est_r2") for c in est_ch]
                diverged = _value(m, law, v, sc, "all", "diverged") > 0
                same = v == "nominal" and kind == "position"
                label = v + (" (= frozen: the law has f2,0)" if same else "")
                label += " — diverged" if diverged else ""
                rows.append([label] + [_num(x) for x in rm]
                            + [_num(100 * (a / b - 1), ".1f") if b > 0 else "—"
                               for a, b in zip(rm, base)]
                            + [_num(x, ".3f") for x in r2])
            out.append((f"{law} ({pairing}) on {sc}", header, rows))
    return out


def _num(v, fmt=".3g"):
    return "—" if v is None or not np.isfinite(v) else format(v, fmt)


def ablation_markdown(res: AblationResult) -> str:
    """The ablation tables and the claim rows as Markdown."""
    lines = ["# Ablation: what the neural estimators buy", "",
             "Variants: published; networks frozen at zero (F̂ = 0, ĝ = ĝ0, D̂ = 0); nominal "
             "model as feed-forward, no networks; oracle (the true F, g, D of SPEC §14.3). "
             "Δ: change of the RMSE against the published law (negative = better than "
             "published). R²: est_r2 of the law's estimate after a 2 s warm-up "
             "(F̂ of the frozen variant is 0, its R² that of zero; ĝ on φ, θ, ψ is constant "
             "in truth, so R² is undefined there and not shown).", ""]
    for title, header, rows in ablation_tables(res):
        lines += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    lines += ["## Claim: the neural estimator improves tracking", "",
              "| law | scenario | verdict | numbers | reason | rule |", "|---|---|---|---|---|---|"]
    for c in res.claims:
        lines.append(f"| {c.claim} | {c.variant} | **{c.verdict}** | {c.numbers} | {c.reason} "
                     f"| {c.rule} |")
    return "\n".join(lines) + "\n"


def write_ablation(res: AblationResult, out_dir) -> list:
    """Write ``ablation.md`` and ``ablation.csv`` (the long table) into ``out_dir``, atomically."""
    from pathlib import Path

    from quadsmc.integrity import atomic_write

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    text = ablation_markdown(res)
    return [atomic_write(out_dir / "ablation.md", lambda path: Path(path).write_text(text)),
            atomic_write(out_dir / "ablation.csv",
                         lambda path: res.metrics.to_csv(path, index=False))]


def adaptation_sweep(scenario="paper-shaped", rates=None, *, gain: str = "xi1",
                     attitude: dict | None = None, position: dict | None = None,
                     duration: float | None = None):
    """est_r2 and tracking of NN-FISMC against one adaptation rate, as one batched run.

    Member b flies ``nn-bftsmc+nn-fismc`` with NN-FISMC's ``gain`` (``"xi1"`` or ``"xi2"``)
    set to ``rates[b]`` on every channel, the other gains from ``attitude``/``position``
    (default the paper's). The curve of ``docs/estimation.md``, "An estimator that learns".

    Parameters
    ----------
    scenario : Scenario or str
    rates : sequence of float
        Default ``10**arange(-3, 4.5, 0.5)``.
    gain : {"xi1", "xi2"}
    attitude, position : dict, optional
        Other gains of the two halves (e.g. centres and widths).
    duration : float, optional

    Returns
    -------
    pandas.DataFrame
        One row per rate: ``rate``, ``diverged``, ``est_r2`` and ``rmse`` per channel
        (columns ``r2_F.z`` …, ``r2_g.z``, ``rmse_z`` …).
    """
    import pandas as pd

    from quadsmc.controllers import make_controller
    from quadsmc.scenario.files import load_scenario
    from quadsmc.simulation.loop import simulate

    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if duration is not None:
        sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
            update={"duration": float(duration)})})
    if gain not in ("xi1", "xi2"):
        raise ValueError(f"gain = {gain!r}: expected 'xi1' or 'xi2'")
    rates = np.asarray(10.0 ** np.arange(-3, 4.5, 0.5) if rates is None else rates, dtype=float)
    att = {**(attitude or {}), gain: rates[:, None]}
    dt = sc.simulation.control_dt
    ctrl = make_controller("nn-bftsmc+nn-fismc", sc.nominal_params(), dt, attitude_gains=att,
                           position_gains=position,
                           cascade={"tilt_max": float(np.deg2rad(sc.actuators.tilt_max_deg))})
    res = simulate(sc, ctrl, batch=rates.size)
    m = res.metrics()
    rows = []
    for b, r in enumerate(rates):
        mb = m[m["member"] == b].set_index(["channel", "metric"])["value"]
        row = {"rate": float(r), "diverged": bool(mb[("all", "diverged")] > 0)}
        for ch in ("z", "phi", "theta", "psi"):
            row[f"r2_F.{ch}"] = float(mb.get((f"F.{ch}", "est_r2"), np.nan))
        row["r2_g.z"] = float(mb.get(("g.z", "est_r2"), np.nan))
        for ch in ("z", "phi", "theta", "psi"):
            row[f"rmse_{ch}"] = float(mb[(ch, "rmse")])
        rows.append(row)
    return pd.DataFrame(rows)
