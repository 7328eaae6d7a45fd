"""The headline metric tables of the paper study, as strings for Markdown and HTML.

Read from a long metrics table (``controller, channel, metric, value``), so a report can be
rebuilt from ``metrics.csv`` alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from quadsmc.report.claims import ATTITUDE_PAIRINGS, DISPLAY, PAIRINGS, POSITION_PAIRINGS, label

__all__ = ["headline_tables", "tables_markdown"]


def _cell(v: float, fmt: str = ".3g", scale: float = 1.0) -> str:
    from quadsmc.table_files import text_value  # the one spelling of "missing" and "never"

    return text_value(v, fmt, scale)


_SYM = {"x": "x", "y": "y", "z": "z", "phi": "φ", "theta": "θ", "psi": "ψ"}
_UNIT = {"x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad"}


def headline_tables(metrics, unavailable: Mapping[str, str] | None = None):
    """Headline metrics of one variant as tables ``(title, header, rows)`` of strings.

    Tables: the attitude/altitude comparison, the position comparison, inputs and
    feasibility of all pairings (errors against the reference as written and the raw attitude
    command), then the second metric set (``*_filtered``) of all pairings. A pairing that did
    not run has one "not available" row.
    """
    unavailable = dict(unavailable or {})
    val: dict[tuple[str, str, str], float] = {}
    for c, ch, m, v in zip(metrics["controller"], metrics["channel"], metrics["metric"],
                           metrics["value"]):
        val[(c, ch, m)] = float(v)

    def row(name, pairing, cells):
        if pairing in unavailable or not any(k[0] == pairing for k in val):
            why = unavailable.get(pairing, "not available")
            return [name, why] + [""] * (len(cells) - 1)
        return [name] + [_cell(val.get((pairing, ch, m), math.nan), *rest)
                         for ch, m, *rest in cells]

    att_cells = ([(ch, "rmse") for ch in ("z", "phi", "theta", "psi")]
                 + [(ch, "sse") for ch in ("z", "phi", "theta", "psi")]
                 + [(ch, "peak_after_2s") for ch in ("phi", "theta")])
    att_header = ["attitude law", "RMSE z [m]", "RMSE φ [rad]", "RMSE θ [rad]", "RMSE ψ [rad]",
                  "SSE z [m]", "SSE φ [rad]", "SSE θ [rad]", "SSE ψ [rad]",
                  "peak φ after 2 s [rad]", "peak θ after 2 s [rad]"]
    att_rows = [row(DISPLAY[law], p, att_cells) for law, p in ATTITUDE_PAIRINGS.items()]

    pos_cells = [(ch, m) for m in ("rise_time", "settling_time", "overshoot") for ch in ("x", "y")]
    pos_cells += [(ch, m) for m in ("rmse", "sse", "itae") for ch in ("x", "y")]
    pos_header = ["position law", "rise x [s]", "rise y [s]", "settling x [s]", "settling y [s]",
                  "overshoot x [%]", "overshoot y [%]", "RMSE x [m]", "RMSE y [m]",
                  "SSE x [m]", "SSE y [m]", "ITAE x [m·s²]", "ITAE y [m·s²]"]
    pos_rows = [row(DISPLAY[law], p, pos_cells) for law, p in POSITION_PAIRINGS.items()]

    in_cells = [(u, "effort") for u in ("u1", "u2", "u3", "u4")]
    in_cells += [(u, "chattering") for u in ("u1", "u2", "u3", "u4")]
    in_cells += [("u1", "peak_u"), ("all", "infeasible_fraction", ".1f", 100.0),
                 ("all", "tilt_limited_fraction", ".1f", 100.0)]
    in_header = ["pairing", "effort u1 [N²s]", "effort u2 [N²s]", "effort u3 [N²s]",
                 "effort u4 [N²m²s]", "chattering u1 [N]", "chattering u2 [N]",
                 "chattering u3 [N]", "chattering u4 [N·m]", "peak u1 [N]", "infeasible [%]",
                 "tilt-limited [%]", "diverged"]
    in_rows = []
    for p in PAIRINGS:
        r = row(label(p), p, in_cells + [("all", "diverged")])
        if len(r) > 2 and r[1] != unavailable.get(p, "not available"):
            d = val.get((p, "all", "diverged"), 0.0)
            r[-1] = f"yes, at {val.get((p, 'all', 'diverged_at'), math.nan):.3g} s" if d > 0 else "no"
        in_rows.append(r)
    chans = ("x", "y", "z", "phi", "theta", "psi")
    f_cells = [(ch, "rmse_filtered") for ch in chans] + [(ch, "sse_filtered") for ch in chans]
    f_header = (["pairing"] + [f"RMSE {_SYM[ch]} [{_UNIT[ch]}]" for ch in chans]
                + [f"SSE {_SYM[ch]} [{_UNIT[ch]}]" for ch in chans])
    f_rows = [row(label(p), p, f_cells) for p in PAIRINGS]
    return [
        ("Attitude/altitude comparison (each under the NN-BFTSMC outer loop)", att_header, att_rows),
        ("Position comparison (each over the NN-FISMC inner loop)", pos_header, pos_rows),
        ("Inputs and feasibility (all pairings, position + attitude)", in_header, in_rows),
        ("Second metric set: errors against the prefiltered reference and the filtered "
         "attitude command (what the controllers track; *_filtered)", f_header, f_rows),
    ]


def tables_markdown(tables) -> str:
    """Markdown of :func:`headline_tables`."""
    out = []
    for title, header, rows in tables:
        out += [f"## {title}", "", "| " + " | ".join(header) + " |",
                "|" + "---|" * len(header)]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        out.append("")
    out.append("RMSE, SSE (mean |e| over the last 2 s), peak |e| after 2 s, ITAE = ∫t|e|dt; rise "
               "10→90 % and settling (2 % band) of the x, y steps. Errors are taken against the "
               "reference as written and, for roll and pitch, against the raw command of (9); the "
               "last table repeats them against the prefiltered reference and the filtered "
               "command. \"never\": the 90 % level or the band is never reached; \"—\": no "
               "value (diverged run). Every metric is defined in docs/metrics.md.")
    return "\n".join(out) + "\n"
