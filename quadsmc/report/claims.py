"""The verdict rules of the paper's claims (SPEC §10 (a)–(d)), computed from a metrics table.

Every verdict is one of :data:`VERDICTS` and is computed here from the long metrics table of
:meth:`quadsmc.SimResult.metrics` (columns ``controller, channel, metric, value``; the
``controller`` is the pairing name, e.g. ``nn-bftsmc+fsmc``) — never typed by hand. The rules
and their thresholds are the fields of :class:`ClaimRules`; ``docs/paper.md`` states them in
words.

Three-valued logic: each rule is a conjunction of comparisons. A comparison whose inputs are
missing (controller not available, run diverged, metric NaN) is undecided. The claim *does
not hold* as soon as one decided comparison fails; otherwise it is *not decidable* if any
comparison is undecided (with the reasons), and *holds* only when every comparison is
decided and true.

Examples
--------
>>> import pandas as pd
>>> empty = pd.DataFrame(columns=["controller", "channel", "metric", "value"])
>>> [c.verdict for c in evaluate_claims(empty, "paper-shaped")]
['not decidable', 'not decidable', 'not decidable', 'not decidable']
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

from quadsmc.controllers.facts import FactTable

__all__ = ["VERDICTS", "CLAIMS", "ATTITUDE_PAIRINGS", "POSITION_PAIRINGS", "DISPLAY",
           "ClaimRules", "ClaimResult", "evaluate_claims", "claims_markdown", "summary_rows",
           "PROPOSED", "PAIRINGS", "pairing_parts", "label"]

HOLDS, FAILS, UNDECIDED = "holds", "does not hold", "not decidable"
#: The three verdicts.
VERDICTS = (HOLDS, FAILS, UNDECIDED)

#: The claims of SPEC §10 as the paper states them.
CLAIMS = {
    "a": "Under FSMC and RISE roll and pitch fail to settle while z and ψ track closely.",
    "b": "NN-FISMC tracks z, φ, θ, ψ in finite time with null steady-state error.",
    "c": "NN-PD-SMC has lower rise and settling times (x, y) than ABFTSMC, and NN-BFTSMC lower "
         "than both.",
    "d": "NN-BFTSMC's position errors converge fastest.",
}

#: Attitude/altitude comparison (SPEC §10): attitude law → pairing, under the NN-BFTSMC outer loop.
ATTITUDE_PAIRINGS = {"nn-fismc": "nn-bftsmc+nn-fismc", "fsmc": "nn-bftsmc+fsmc",
                     "rise": "nn-bftsmc+rise"}
#: Position comparison (SPEC §10): position law → pairing, over the NN-FISMC inner loop.
POSITION_PAIRINGS = {"nn-bftsmc": "nn-bftsmc+nn-fismc", "nn-pd-smc": "nn-pd-smc+nn-fismc",
                     "abftsmc": "abftsmc+nn-fismc"}
#: Names as the paper writes them: each registered class's ``display_name`` (its registry
#: name when it declares none), a read-only view of the registry.
DISPLAY = FactTable(lambda f: f.display_name)

_SYM = {"z": "z", "phi": "φ", "theta": "θ", "psi": "ψ", "x": "x", "y": "y"}


@dataclasses.dataclass(frozen=True)
class ClaimRules:
    """Thresholds of the claim rules (see ``docs/paper.md``).

    Parameters
    ----------
    fail_ratio : (a) a baseline's roll or pitch "fails to settle" when its steady-state error
        or its peak error after 2 s is at least ``fail_ratio`` times NN-FISMC's.
    close_rmse_z : (a) "z tracks closely": RMSE of z at most this, m.
    close_rmse_psi : (a) "ψ tracks closely": RMSE of ψ at most this, rad.
    ss_tol_z : (b) "null steady-state error" of z: steady-state error at most this, m.
    ss_tol_angle : (b) the same for φ, θ, ψ, rad (default 1°).
    errors : which error every rule reads (docs/metrics.md): ``"written"`` (default) against
        the reference as written and the raw attitude command of (9); ``"filtered"`` against
        the prefiltered reference and the command filter's output (the ``*_filtered`` metrics).
    attitude, position : the pairings of the two comparisons (law → pairing name).
    """

    fail_ratio: float = 2.0
    close_rmse_z: float = 0.05
    close_rmse_psi: float = 0.05
    ss_tol_z: float = 0.02
    ss_tol_angle: float = math.radians(1.0)
    errors: str = "written"
    attitude: Mapping[str, str] = dataclasses.field(default_factory=lambda: dict(ATTITUDE_PAIRINGS))
    position: Mapping[str, str] = dataclasses.field(default_factory=lambda: dict(POSITION_PAIRINGS))


@dataclasses.dataclass(frozen=True)
class ClaimResult:
    """The verdict on one claim in one variant.

    ``numbers`` lists the measured values behind the verdict; ``reason`` says why (which
    comparison failed, or which inputs were missing).
    """

    claim: str
    variant: str
    verdict: str
    numbers: str
    reason: str
    rule: str


class _Missing(Exception):
    pass


class _Table:
    """Look-ups in one variant's long metrics table, raising :class:`_Missing` with a reason."""

    def __init__(self, metrics, errors: str = "written"):
        # The error metrics of the chosen set answer to their plain names.
        from quadsmc.simulation.metrics import ERROR_METRICS, FILTERED_SUFFIX

        self._alias = ({m: m + FILTERED_SUFFIX for m in ERROR_METRICS} if errors == "filtered"
                       else {})
        self._v: dict[tuple[str, str, str], float] = {}
        for c, ch, m, v in zip(metrics["controller"], metrics["channel"], metrics["metric"],
                               metrics["value"]):
            self._v[(str(c), str(ch), str(m))] = float(v)
        self.controllers = {k[0] for k in self._v}

    def get(self, pairing: str, channel: str, metric: str) -> float:
        if pairing not in self.controllers:
            raise _Missing(f"{pairing}: not available")
        if self._v.get((pairing, "all", "diverged"), 0.0) > 0:
            at = self._v.get((pairing, "all", "diverged_at"), math.nan)
            raise _Missing(f"{pairing}: diverged at t = {at:.3g} s")
        v = self._v.get((pairing, channel, self._alias.get(metric, metric)), math.nan)
        if math.isnan(v):
            raise _Missing(f"{pairing}: {metric} of {channel} missing")
        return v


def _fmt(v: float, unit: str = "") -> str:
    if math.isinf(v):
        return "never"
    return f"{v:.3g}{unit}"


class _Conj:
    """A conjunction of comparisons in three-valued logic, collecting numbers and reasons."""

    def __init__(self):
        self.failed: list[str] = []
        self.missing: list[str] = []
        self.numbers: list[str] = []

    def check(self, fn, fail_text):
        """``fn()`` returns a bool (may raise _Missing); on False, record ``fail_text``."""
        try:
            ok = fn()
        except _Missing as exc:
            if str(exc) not in self.missing:
                self.missing.append(str(exc))
            return None
        if not ok:
            self.failed.append(fail_text() if callable(fail_text) else fail_text)
        return ok

    def verdict(self) -> tuple[str, str]:
        if self.failed:
            return FAILS, "; ".join(self.failed)
        if self.missing:
            return UNDECIDED, "missing inputs: " + "; ".join(self.missing)
        return HOLDS, "every comparison holds"


def _claim_a(tab: _Table, r: ClaimRules) -> _Conj:
    conj = _Conj()
    nn = r.attitude["nn-fismc"]
    for law in ("fsmc", "rise"):
        pairing = r.attitude[law]
        name = DISPLAY[law]
        for ch in ("phi", "theta"):
            def fails(ch=ch, pairing=pairing, name=name):
                sse, peak = tab.get(pairing, ch, "sse"), tab.get(pairing, ch, "peak_after_2s")
                sse0, peak0 = tab.get(nn, ch, "sse"), tab.get(nn, ch, "peak_after_2s")
                rs = sse / sse0 if sse0 > 0 else math.inf
                rp = peak / peak0 if peak0 > 0 else math.inf
                conj.numbers.append(f"{name} {_SYM[ch]}: SSE {_fmt(sse)} rad (×{rs:.2g} NN-FISMC),"
                                    f" peak after 2 s {_fmt(peak)} rad (×{rp:.2g})")
                return rs >= r.fail_ratio or rp >= r.fail_ratio
            conj.check(fails, f"{name} {_SYM[ch]} settles (SSE and peak after 2 s both below "
                              f"{r.fail_ratio:g}× NN-FISMC's)")
        for ch, tol, unit in (("z", r.close_rmse_z, " m"), ("psi", r.close_rmse_psi, " rad")):
            def close(ch=ch, tol=tol, unit=unit, pairing=pairing, name=name):
                v = tab.get(pairing, ch, "rmse")
                conj.numbers.append(f"{name} RMSE {_SYM[ch]} {_fmt(v, unit)}")
                return v <= tol
            conj.check(close, f"{name} {_SYM[ch]} RMSE above {tol:g}{unit}")
    return conj


def _claim_b(tab: _Table, r: ClaimRules) -> _Conj:
    conj = _Conj()
    nn = r.attitude["nn-fismc"]
    for ch in ("z", "phi", "theta", "psi"):
        tol, unit = (r.ss_tol_z, " m") if ch == "z" else (r.ss_tol_angle, " rad")

        def ok(ch=ch, tol=tol, unit=unit):
            v = tab.get(nn, ch, "sse")
            conj.numbers.append(f"SSE {_SYM[ch]} {_fmt(v, unit)}")
            return v <= tol
        conj.check(ok, f"NN-FISMC {_SYM[ch]} SSE above {tol:.3g}{unit}")
    return conj


def _lower(conj: _Conj, tab: _Table, r: ClaimRules, a: str, b: str, ch: str, metric: str):
    pa, pb = r.position[a], r.position[b]

    def ok():
        va, vb = tab.get(pa, ch, metric), tab.get(pb, ch, metric)
        conj.numbers.append(f"{metric.replace('_', ' ')} {ch}: {DISPLAY[a]} {_fmt(va, ' s')} vs "
                            f"{DISPLAY[b]} {_fmt(vb, ' s')}" if metric != "itae" else
                            f"ITAE {ch}: {DISPLAY[a]} {_fmt(va)} vs {DISPLAY[b]} {_fmt(vb)} m·s²")
        return va < vb  # inf < inf is False: a law that never settles is not faster
    label = metric.replace("_", " ")
    conj.check(ok, f"{DISPLAY[a]} {label} of {ch} not lower than {DISPLAY[b]}'s")


def _claim_c(tab: _Table, r: ClaimRules) -> _Conj:
    conj = _Conj()
    for metric in ("rise_time", "settling_time"):
        for ch in ("x", "y"):
            for a, b in (("nn-pd-smc", "abftsmc"), ("nn-bftsmc", "nn-pd-smc"),
                         ("nn-bftsmc", "abftsmc")):
                _lower(conj, tab, r, a, b, ch, metric)
    return conj


def _claim_d(tab: _Table, r: ClaimRules) -> _Conj:
    conj = _Conj()
    for ch in ("x", "y"):
        for b in ("nn-pd-smc", "abftsmc"):
            _lower(conj, tab, r, "nn-bftsmc", b, ch, "itae")
    return conj


_ERRORS_TEXT = {
    "written": "errors against the reference as written, φ, θ against the raw command of (9)",
    "filtered": "errors against the prefiltered reference, φ, θ against the filtered command",
}

_RULES = {
    "a": ("for each of FSMC, RISE: φ and θ each have SSE or peak |e| after 2 s ≥ {fail_ratio:g}× "
          "NN-FISMC's, and RMSE z ≤ {close_rmse_z:g} m, RMSE ψ ≤ {close_rmse_psi:g} rad", _claim_a),
    "b": ("NN-FISMC not diverged and SSE (mean |e|, last 2 s) ≤ {ss_tol_z:g} m for z and "
          "≤ {ss_tol_angle:.4g} rad (1°) for φ, θ, ψ", _claim_b),
    "c": ("for x and y, rise time and settling time (2 % band): NN-PD-SMC < ABFTSMC, "
          "NN-BFTSMC < NN-PD-SMC and NN-BFTSMC < ABFTSMC (never settling is not lower)", _claim_c),
    "d": ("for x and y, ITAE = ∫t|e|dt of NN-BFTSMC < that of NN-PD-SMC and of ABFTSMC",
          _claim_d),
}


def evaluate_claims(metrics, variant: str, rules: ClaimRules | None = None) -> list[ClaimResult]:
    """Verdicts on claims (a)–(d) for one variant.

    Parameters
    ----------
    metrics : pandas.DataFrame
        Long metrics table (``controller, channel, metric, value``; an optional ``variant``
        column is filtered on ``variant``). Controllers are pairing names.
    variant : str
        The variant (scenario name) these metrics belong to.
    rules : ClaimRules, optional
        Thresholds; default :class:`ClaimRules()`.

    Returns
    -------
    list of ClaimResult
        One per claim, in order a, b, c, d.
    """
    rules = rules or ClaimRules()
    if rules.errors not in ("written", "filtered"):
        raise ValueError(f"ClaimRules.errors = {rules.errors!r}: expected written or filtered")
    if "variant" in getattr(metrics, "columns", ()):
        metrics = metrics[metrics["variant"] == variant]
    tab = _Table(metrics, rules.errors)
    out = []
    for key, (rule, fn) in _RULES.items():
        conj = fn(tab, rules)
        verdict, reason = conj.verdict()
        text = rule.format(**dataclasses.asdict(rules))
        if key != "c":  # (c) reads step times against the written step target only
            text += f" ({_ERRORS_TEXT[rules.errors]})"
        out.append(ClaimResult(key, variant, verdict, "; ".join(conj.numbers), reason, text))
    return out


def summary_rows(results: Sequence[ClaimResult], variants: Sequence[str]) -> list[list[str]]:
    """Rows ``[claim, verdict per variant…, summary]`` of the across-variant summary."""
    rows = []
    for key in CLAIMS:
        per = {c.variant: c.verdict for c in results if c.claim == key}
        held = [v for v in variants if per.get(v) == HOLDS]
        decided = [v for v in variants if per.get(v) in (HOLDS, FAILS)]
        text = f"holds in {len(held)} of {len(variants)} variants"
        if len(decided) < len(variants):
            text += f" ({len(variants) - len(decided)} not decidable)"
        rows.append([f"({key})", *(per.get(v, UNDECIDED) for v in variants), text])
    return rows


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def claims_markdown(results: Sequence[ClaimResult], variants: Sequence[str], *,
                    header: str = "") -> str:
    """``claims.md``: the summary across variants, then one table per variant."""
    lines = ["# The paper's claims (SPEC §10), checked against the measured metrics", ""]
    if header:
        lines += [header, ""]
    lines += ["Verdicts are computed by `quadsmc/report/claims.py` from the metrics tables "
              "(rules in `docs/paper.md`).", "", "## Claims", ""]
    lines += [f"- ({k}) {v}" for k, v in CLAIMS.items()]
    lines += ["", "## Summary across variants", "",
              "| claim | " + " | ".join(variants) + " | summary |",
              "|---|" + "---|" * len(variants) + "---|"]
    for row in summary_rows(results, variants):
        lines.append("| " + " | ".join(row) + " |")
    for v in variants:
        lines += ["", f"## {v}", "", "| claim | verdict | measured | why | rule |",
                  "|---|---|---|---|---|"]
        for c in results:
            if c.variant == v:
                lines.append(f"| ({c.claim}) | **{c.verdict}** | {_md_cell(c.numbers) or '—'} | "
                             f"{_md_cell(c.reason)} | {_md_cell(c.rule)} |")
    return "\n".join(lines) + "\n"


#: The paper's pairing (position + attitude).
PROPOSED = "nn-bftsmc+nn-fismc"
#: The five distinct pairings of the two comparisons, proposed first.
PAIRINGS = tuple(dict.fromkeys([*ATTITUDE_PAIRINGS.values(), *POSITION_PAIRINGS.values()]))


def pairing_parts(pairing: str) -> tuple[str, str]:
    """``(position, attitude)`` names of a pairing ``POSITION+ATTITUDE``."""
    pos, _, att = pairing.partition("+")
    return pos, att


def label(pairing: str) -> str:
    """Display name of a pairing, e.g. ``NN-BFTSMC + FSMC``."""
    pos, att = pairing_parts(pairing)
    return f"{DISPLAY.get(pos, pos)} + {DISPLAY.get(att, att)}"
