"""The study's self-contained HTML report (``report.html``).

One file, no network: figures embedded as base64 PNG, styles inline, one small inline script
that counts the images the browser decoded (``#img-status``, read by the browser test). It
holds the provenance (quadsmc version, git commit, gains), the claims with their verdicts and
rules, and per variant the scenario's description and disturbance reading, the headline
metrics tables and Figs. 2–6 with the 3-D trajectory.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

__all__ = ["render_report", "write_report", "FIGURES"]

#: Figures of each variant, in report order, with their captions.
FIGURES = (
    ("fig2", "Fig. 2 — z, φ, θ, ψ of NN-FISMC, FSMC and RISE (each under NN-BFTSMC) against "
             "the desired values"),
    ("fig3", "Fig. 3 — their errors"),
    ("fig4", "Fig. 4 — x and y of NN-BFTSMC, NN-PD-SMC and ABFTSMC (each over NN-FISMC)"),
    ("fig5", "Fig. 5 — their errors"),
    ("fig6", "Fig. 6 — inputs u1…u4 of the proposed pair"),
    ("fig7", "Fig. 7 (beyond the paper) — estimates against the truth: NN-FISMC F̂, NN-BFTSMC D̂, "
             "ADRC z3, R² in the legends"),
    ("trajectory3d", "3-D trajectory of every pairing with the reference"),
)

_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: right; vertical-align: top; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
table.claims td { text-align: left; max-width: 420px; }
.holds { background: #d9f2d9; } .does-not-hold { background: #f9d6d5; }
.not-decidable { background: #eeeeee; }
pre { background: #f7f7f7; padding: 0.6em; white-space: pre-wrap; font-size: 0.85em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; }
.scroll { overflow-x: auto; }
"""

_SCRIPT = """
function quadsmcCountImages() {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
  }
  document.getElementById('img-status').textContent =
    'images loaded: ' + ok + ' of ' + imgs.length;
}
window.addEventListener('load', quadsmcCountImages);
"""


def _e(s) -> str:
    return html.escape(str(s))


def _table(header, rows, cls: str = "") -> str:
    out = [f'<div class="scroll"><table class="{cls}"><thead><tr>']
    out += [f"<th>{_e(h)}</th>" for h in header]
    out.append("</tr></thead><tbody>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _verdict_cell(v: str) -> str:
    return f'<td class="{v.replace(" ", "-")}"><b>{_e(v)}</b></td>'


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{_e(alt)}">'


def _claims_table(claims) -> str:
    """The claims table of one variant: claim, verdict, what was measured, why, the rule."""
    rows = "".join(f"<tr><td>({_e(c.claim)})</td>{_verdict_cell(c.verdict)}"
                   f"<td>{_e(c.numbers) or '—'}</td><td>{_e(c.reason)}</td>"
                   f"<td>{_e(c.rule)}</td></tr>" for c in claims)
    return ('<table class="claims"><thead><tr><th>claim</th><th>verdict</th>'
            "<th>measured</th><th>why</th><th>rule</th></tr></thead>"
            f"<tbody>{rows}</tbody></table>")


def render_report(study) -> str:
    """The HTML text of the report of a :class:`~quadsmc.studies.paper.StudyResult`."""
    from quadsmc.scenario.files import load_scenario
    from quadsmc.report.claims import CLAIMS, summary_rows
    from quadsmc.report.tables import headline_tables

    prov = dict(study.provenance)
    prov["wall time of the study"] = (f"{study.wall_time:.1f} s" if study.wall_time == study.wall_time
                                      else "—")
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             "<title>quadsmc — reproduction of the paper's simulation study</title>",
             f"<style>{_CSS}</style></head><body>",
             "<h1>Reproduction of the simulation study of “Adaptive Control of Quadrotor with "
             "Neural disturbance Estimator” (2024, §IV)</h1>",
             '<p id="img-status">images loaded: (script did not run)</p>',
             '<section id="provenance"><h2>Provenance and gains</h2>',
             _table(["item", "value"], list(prov.items())),
             _table(["controller", "gains used"], list(study.gain_source.items())),
             "<p>Simulation time per pairing (three variants in one batch): "
             + _e(", ".join(f"{p} {s:.1f} s" for p, s in study.sim_times.items())) + "</p>",
             "<p>Rerun with <code>quadsmc paper --out DIR</code> (add <code>--quick</code> for "
             "4 s runs, <code>--gains tuned</code> for the tuned gains); see "
             "<code>docs/paper.md</code>.</p></section>"]

    parts.append('<section id="claims"><h2>Claims (SPEC §10)</h2><ul>')
    parts += [f"<li>({k}) {_e(v)}</li>" for k, v in CLAIMS.items()]
    parts.append("</ul><h3>Summary across variants</h3><p>The measured numbers and the rule "
                 "behind each verdict are in each variant's section below.</p>")
    srows = summary_rows(study.claims, study.variants)
    head = "".join(f"<th>{_e(h)}</th>" for h in ["claim", *study.variants, "summary"])
    body = "".join("<tr><td>" + _e(r[0]) + "</td>" + "".join(_verdict_cell(v) for v in r[1:-1])
                   + f"<td>{_e(r[-1])}</td></tr>" for r in srows)
    parts.append(f'<table class="claims"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>')
    parts.append("</section>")

    for v in study.variants:
        sc = load_scenario(v)
        parts.append(f'<section class="variant" id="{_e(v)}"><h2>Variant {_e(v)}</h2>')
        parts.append(f"<h3>Scenario</h3><pre>{_e(sc.description.strip())}</pre>")
        parts.append(f"<h3>Disturbance reading</h3><pre>{_e(sc.disturbance.reading.strip())}</pre>")
        parts.append("<h3>Figures</h3>")
        for name, caption in FIGURES:
            png = study.out_dir / v / f"{name}.png"
            if png.exists():
                parts.append(f"<figure>{_img(png, caption)}<figcaption>{_e(caption)} "
                             f"({_e(v)})</figcaption></figure>")
            else:
                parts.append(f"<p>{_e(caption)}: not drawn.</p>")
        parts.append("<h3>Headline metrics</h3>")
        mv = study.metrics[study.metrics["variant"] == v]
        for title, header, rows in headline_tables(mv, study.unavailable):
            parts.append(f"<h4>{_e(title)}</h4>" + _table(header, rows))
        parts.append(f"<h3>Claims in {_e(v)}</h3>")
        parts.append(_claims_table(c for c in study.claims if c.variant == v))
        parts.append("</section>")
    if getattr(study, "rotors", None) is not None:
        sec = study.rotors
        for v in sec.variants:
            gains = "auto gains" if v == "paper-rotors" else "benchmark-tuned gains"
            parts.append(f'<section class="variant" id="{_e(v)}"><h2>On real actuators '
                         f"({_e(v)}, {gains}, anti-windup on; docs/actuators.md)</h2>")
            for title, header, rows in headline_tables(sec.metrics[sec.metrics.variant == v]):
                parts.append(f"<h4>{_e(title)}</h4>" + _table(header, rows))
            parts.append(_claims_table(c for c in sec.claims if c.variant == v) + "</section>")
    parts.append(f"<script>{_SCRIPT}</script></body></html>")
    return "\n".join(parts)


def write_report(study, path) -> Path:
    """Write :func:`render_report` atomically to ``path``; returns it."""
    from quadsmc.integrity import atomic_write

    text = render_report(study)
    return atomic_write(Path(path), lambda p: Path(p).write_text(text, encoding="utf-8"))
