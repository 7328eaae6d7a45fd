"""The paper's Figs. 2–6 and a 3-D trajectory, drawn from the study's results (SPEC §10).

- Fig. 2: z, φ, θ, ψ of the attitude/altitude comparison (NN-FISMC, FSMC, RISE, each under
  the NN-BFTSMC outer loop) against their desired values. z and ψ are overlaid, the largest
  excursion drawn first; φ and θ get one row per law (shared scale), each with its own
  commands: the raw command of (9) dashed black, the command filter's output dotted grey.
- Fig. 3: the errors of Fig. 2, in the same layout, against the reference as written and,
  for φ, θ, the raw command (the default metrics, docs/metrics.md).
- Fig. 4: x and y of the position comparison (NN-BFTSMC, NN-PD-SMC, ABFTSMC, each over
  NN-FISMC) against the reference as written (dashed), with the prefiltered reference the
  controllers are given dotted in the shaped variant.
- Fig. 5: the errors of Fig. 4, against the reference as written.
- Fig. 6: the inputs u1…u4 of the proposed pair only (NN-BFTSMC + NN-FISMC): overlaying five
  chattering input traces makes every one unreadable; the baselines' effort and chattering are
  in the metrics tables. Axis limits follow the bulk of each signal (0.5–99.5 % quantiles after
  the first 0.2 s); a larger initial peak is written on the axis rather than squashing it.
- ``trajectory3d``: the paths of all pairings with the reference.
- Fig. 7 (beyond the paper, SPEC §14.3): each estimate against its truth over time, per
  channel — F̂ of NN-FISMC and D̂ of NN-BFTSMC (the paper's pair), z3 of ADRC
  (``adrc-pos+adrc``) — with est_r2 after the 2 s warm-up in the legend.

Lines are decimated for drawing (at most ~2500 points per line; the inputs keep each bucket's
minimum and maximum so chattering stays visible). Every function returns the written paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsmc.controllers.facts import FactTable
from quadsmc.report.claims import ATTITUDE_PAIRINGS, DISPLAY, POSITION_PAIRINGS, PROPOSED
from quadsmc.report.figures import _pyplot, write_image

__all__ = ["fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "trajectory3d", "draw", "FIGURES",
           "attitude_figures", "position_figures", "FORMATS", "COLORS"]

#: Formats every figure is written in.
FORMATS = ("png", "svg")
#: One colour per law (each class's ``color``, the proposed ones red), the same in every
#: figure: a read-only view of the registry.
COLORS = FactTable(lambda f: f.color)
#: A pairing of a comparison takes the colour of the law it compares (the paper's pair is red
#: in both); any other pairing gets matplotlib's cycle.
_PAIR_COLORS = {pairing: COLORS[law] for comparison in (ATTITUDE_PAIRINGS, POSITION_PAIRINGS)
                for law, pairing in comparison.items()}
#: The laws in the paper's order: the attitude comparison's, then the position comparison's.
_LAW_ORDER = (*ATTITUDE_PAIRINGS, *POSITION_PAIRINGS)
_MAX_POINTS = 2500


def _stride(n: int) -> int:
    return max(1, int(np.ceil(n / _MAX_POINTS)))


def _thin(t, y):
    s = _stride(len(t))
    return t[::s], y[::s]


def _envelope(t, y):
    """Min/max per bucket, interleaved, so that fast oscillation survives decimation."""
    s = _stride(len(t))
    if s == 1:
        return t, y
    n = (len(t) // s) * s
    tb, yb = t[:n].reshape(-1, s), y[:n].reshape(-1, s)
    lo, hi = yb.min(axis=1), yb.max(axis=1)
    tt = np.repeat(tb[:, 0], 2)
    tt[1::2] = tb[:, -1]
    yy = np.empty(2 * lo.size)
    yy[0::2], yy[1::2] = lo, hi
    return tt, yy


def _title(fig, text, variant, extra=""):
    fig.suptitle(f"{text} — variant {variant}" + (f"\n{extra}" if extra else ""), fontsize=12)


def _missing_note(ax, names):
    if names:
        ax.text(0.99, 0.02, "not available: " + ", ".join(names), transform=ax.transAxes,
                ha="right", va="bottom", fontsize=8, color="0.35")


def _shared_legend(fig, axes, extra=()):
    """One legend for the whole figure, under the title (unique labels of every axes).

    The laws come first in the paper's order (whatever order they were drawn in), then the
    other entries as drawn.
    """
    seen = {}
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    for h in extra:
        seen.setdefault(h.get_label(), h)
    rank = {DISPLAY[law]: k for k, law in enumerate(_LAW_ORDER)}
    seen = dict(sorted(seen.items(), key=lambda kv: rank.get(kv[0], len(rank))))
    if seen:
        h = fig.get_figheight()
        top = 1.0 - 0.42 / h
        rows = (len(seen) + 3) // 4
        fig.legend(list(seen.values()), list(seen.keys()), loc="upper center", ncol=min(4, len(seen)),
                   fontsize=8.5, frameon=False, bbox_to_anchor=(0.5, top))
        fig._quadsmc_top = top - (0.19 * rows + 0.12) / h


def _finish(fig, path, tight=False):
    """Lay out, save in :data:`FORMATS` atomically, close. ``tight=False`` skips the second
    layout pass of ``bbox_inches="tight"`` (tight_layout already fits the labels)."""
    from quadsmc.integrity import atomic_write

    plt = _pyplot()
    if not tight:
        fig.tight_layout()
        fig.subplots_adjust(top=getattr(fig, "_quadsmc_top", 1.0 - 0.5 / fig.get_figheight()))
    written = []
    for fmt in FORMATS:
        target = Path(path).with_suffix(f".{fmt}")
        atomic_write(target, lambda tmp, fmt=fmt: write_image(
            fig, tmp, fmt, 110, "tight" if tight else None))
        written.append(target)
    plt.close(fig)
    return written


def _robust_limits(ax, t, y, t_skip=0.2, unit=""):
    """Limits from the 0.5–99.5 % quantiles after ``t_skip``; note a clipped initial peak."""
    late = y[:, t[: y.shape[1]] >= t_skip] if y.ndim == 2 else y[t >= t_skip]
    late = late[np.isfinite(late)]
    if late.size == 0:
        return
    lo, hi = np.quantile(late, [0.005, 0.995])
    pad = 0.1 * max(hi - lo, 1e-9)
    lo, hi = lo - pad, hi + pad
    peak = np.nanmax(np.abs(y[np.isfinite(y)])) if np.isfinite(y).any() else 0.0
    if peak > max(abs(lo), abs(hi)) * 1.05:
        ax.text(0.985, 0.92, f"axis clipped: peak |u| = {peak:.3g}{unit}",
                transform=ax.transAxes, fontsize=9, va="top", ha="right", color="0.15",
                bbox=dict(facecolor="white", edgecolor="0.6", boxstyle="round,pad=0.3"))
    ax.set_ylim(lo, hi)


_ATT_CHANNELS = [("z", 2, "z [m]"), ("phi", 3, "φ [rad]"), ("theta", 4, "θ [rad]"),
                 ("psi", 5, "ψ [rad]")]


def _att_present(runs):
    present = [(law, p, runs.get(p)) for law, p in ATTITUDE_PAIRINGS.items()
               if runs.get(p) is not None]
    missing = [DISPLAY[law] for law, p in ATTITUDE_PAIRINGS.items() if runs.get(p) is None]
    return present, missing


def _pos_present(runs):
    present = [(law, p, runs.get(p)) for law, p in POSITION_PAIRINGS.items()
               if runs.get(p) is not None]
    missing = [DISPLAY[law] for law, p in POSITION_PAIRINGS.items() if runs.get(p) is None]
    return present, missing


def _draw_order(present, values):
    """``present`` sorted so the largest signal is drawn first and the smallest on top."""
    size = {p: float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 0.0
            for (_, p, _), v in zip(present, values)}
    return sorted(present, key=lambda item: -size[item[1]])


def _attitude_grid(present, missing, errors: bool, variant, title, path):
    """z and ψ overlaid (full width); φ and θ one row per law, so no law hides another.

    ``errors=False``: the states with their desired values — z_d, ψ_d as written (black
    dashed); per law its raw command φ_d, θ_d of (9) (black dashed, what the errors are taken
    against) and the command filter's output (grey dotted). ``errors=True``: the errors
    against the reference as written and the raw command (:meth:`SimResult.errors`).
    """
    from matplotlib.gridspec import GridSpec
    from matplotlib.lines import Line2D

    plt = _pyplot()
    rows = max(1, len(present))
    fig = plt.figure(figsize=(11, 4.2 + 1.9 * rows))
    gs = GridSpec(2 + rows, 2, figure=fig, height_ratios=[1.3] + [1.0] * rows + [1.3])
    ax_z = fig.add_subplot(gs[0, :])
    ax_psi = fig.add_subplot(gs[-1, :], sharex=ax_z)
    grid = [(fig.add_subplot(gs[1 + k, 0], sharex=ax_z), fig.add_subplot(gs[1 + k, 1], sharex=ax_z))
            for k in range(rows)]
    errs = {p: res.errors() for _, p, res in present}
    sym = {"z": "z", "phi": "φ", "theta": "θ", "psi": "ψ"}
    unit = {"z": "m", "phi": "rad", "theta": "rad", "psi": "rad"}
    for ax, ch, i in ((ax_z, "z", 2), (ax_psi, "psi", 5)):
        vals = [errs[p][ch][0] if errors else res.x[0, :, i] for _, p, res in present]
        for law, p, res in _draw_order(present, [v - (0 if errors else np.nanmean(v)) for v in vals]):
            v = errs[p][ch][0] if errors else res.x[0, :, i]
            ax.plot(*_thin(res.t, v), color=COLORS[law], lw=1.2, alpha=0.85, label=DISPLAY[law])
        if present and not errors:
            res = present[0][2]
            ax.plot(*_thin(res.t, res.ref_written[:, 2 if ch == "z" else 3]), "k--", lw=1.0,
                    label="desired (as written)")
        ax.set_ylabel(f"$e_{{{sym[ch]}}}$ [{unit[ch]}]" if errors else f"{sym[ch]} [{unit[ch]}]")
    for (law, p, res), pair in zip(present, grid):
        raw = res.signals.get("att_ref_raw", res.signals.get("att_ref"))
        filt = res.signals.get("att_ref")
        for ax, ch, j in zip(pair, ("phi", "theta"), (0, 1)):
            if errors:
                ax.plot(*_thin(res.t, errs[p][ch][0]), color=COLORS[law], lw=1.1)
            else:
                ax.plot(*_thin(res.t, res.x[0, :, 3 + j]), color=COLORS[law], lw=1.2)
                if raw is not None:
                    ax.plot(*_thin(res.t[:-1], raw[0, :, j]), "k--", lw=0.9)
                if filt is not None and filt is not raw:
                    ax.plot(*_thin(res.t[:-1], filt[0, :, j]), color="0.45", ls=":", lw=0.9)
            ax.text(0.01, 0.93, f"{DISPLAY[law]}: {sym[ch]}", transform=ax.transAxes, fontsize=9,
                    va="top", color=COLORS[law], fontweight="bold",
                    bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.5))
            ax.set_ylabel(f"$e_{{{sym[ch]}}}$ [rad]" if errors else f"{sym[ch]} [rad]")
    # One scale per column, so the rows compare at a glance.
    for col in range(2):
        axes = [pair[col] for pair in grid]
        lo = min(a.get_ylim()[0] for a in axes)
        hi = max(a.get_ylim()[1] for a in axes)
        for a in axes:
            a.set_ylim(lo, hi)
    every = [ax_z, ax_psi, *(a for pair in grid for a in pair)]
    for ax in every:
        ax.grid(alpha=0.3)
        if errors:
            ax.axhline(0.0, color="k", lw=0.6)
        if ax is not ax_psi:
            ax.tick_params(labelbottom=False)
    ax_psi.set_xlabel("t [s]")
    extra = [] if errors else [
        Line2D([], [], color="k", ls="--", lw=0.9, label="φ_d, θ_d: raw command of (9)"),
        Line2D([], [], color="0.45", ls=":", lw=0.9, label="after the command filter")]
    _shared_legend(fig, [ax_z], extra)
    _missing_note(ax_z, missing)
    _title(fig, title, variant)
    return _finish(fig, path)


def fig2(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 2 of one variant: z, φ, θ, ψ of the attitude comparison against desired.

    z and ψ of the three laws overlaid (largest excursion drawn first); φ and θ one row per
    law, each with its own commands (:func:`_attitude_grid`).

    Parameters
    ----------
    runs : dict
        Pairing name → :class:`~quadsmc.SimResult` (single member) or None if not available.
    variant : str
        Scenario name, for the title.
    out_dir : path
        Folder of ``fig2.png`` and ``fig2.svg``.
    """
    present, missing = _att_present(runs)
    return _attitude_grid(present, missing, False, variant,
                          "Fig. 2 — altitude and attitude: NN-FISMC vs FSMC vs RISE "
                          "(under NN-BFTSMC)", Path(out_dir) / "fig2")


def _error_figure(present, missing, channels, title, variant, path, height):
    """Errors of each law over ``channels`` (``(name, y-label)``), one panel each; the law
    with the largest error is drawn first so the smaller ones stay visible."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(channels), 1, figsize=(10, height), sharex=True)
    errs = {p: res.errors() for _, p, res in present}
    for ax, (ch, _) in zip(axes, channels):
        for law, p, res in _draw_order(present, [errs[p][ch][0] for _, p, _ in present]):
            ax.plot(*_thin(res.t, errs[p][ch][0]), color=COLORS[law], lw=1.1, alpha=0.85,
                    label=DISPLAY[law])
    for ax, (_, label) in zip(axes, channels):
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    _shared_legend(fig, axes)
    axes[-1].set_xlabel("t [s]")
    _missing_note(axes[0], missing)
    _title(fig, title, variant)
    return _finish(fig, path)


def fig3(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 3 of one variant: the errors of Fig. 2 (arguments as :func:`fig2`), against the
    reference as written and, for φ, θ, the raw command of (9)."""
    present, missing = _att_present(runs)
    return _attitude_grid(present, missing, True, variant,
                          "Fig. 3 — altitude and attitude errors (against the reference as "
                          "written; φ, θ against the raw command)", Path(out_dir) / "fig3")


def fig4(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 4 of one variant: x, y of the position comparison against desired."""
    plt = _pyplot()
    present, missing = _pos_present(runs)
    any_res = next((r for r in runs.values() if r is not None), None)

    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for law, p, res in present:
        for ax, i in zip(axes, (0, 1)):
            ax.plot(*_thin(res.t, res.x[0, :, i]), color=COLORS[law], lw=1.3, label=DISPLAY[law])
    if any_res is not None:
        for ax, i, ch in zip(axes, (0, 1), ("x", "y")):
            ax.plot(*_thin(any_res.t, any_res.ref_written[:, i]), "k--", lw=1.0,
                    label="desired (as written)")
            if not np.array_equal(any_res.ref.r[:, i], any_res.ref_written[:, i]):
                ax.plot(*_thin(any_res.t, any_res.ref.r[:, i]), color="0.35", ls=":", lw=1.1,
                        label="prefiltered (what the controller is given)")
    for ax, lab in zip(axes, ("x [m]", "y [m]")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    _shared_legend(fig, axes)
    axes[-1].set_xlabel("t [s]")
    _missing_note(axes[0], missing)
    _title(fig, "Fig. 4 — horizontal position: NN-BFTSMC vs NN-PD-SMC vs ABFTSMC (over NN-FISMC)",
           variant)
    return _finish(fig, Path(out_dir) / "fig4")


def fig5(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 5 of one variant: the errors of Fig. 4."""
    present, missing = _pos_present(runs)
    return _error_figure(present, missing, [("x", "$e_x$ [m]"), ("y", "$e_y$ [m]")],
                         "Fig. 5 — horizontal position errors (against the reference as written)",
                         variant, Path(out_dir) / "fig5", 7)


def fig6(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 6 of one variant: the inputs of the proposed pair (see the module docstring)."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    res = runs.get(PROPOSED)
    labels = ("$u_1$ [N]", "$u_2$ [N]", "$u_3$ [N]", "$u_4$ [N·m]")
    units = (" N", " N", " N", " N·m")
    if res is not None:
        tu = res.t[:-1]
        for i, ax in enumerate(axes):
            ax.plot(*_envelope(tu, res.u[0, :, i]), color=_PAIR_COLORS[PROPOSED], lw=0.7,
                    label="NN-BFTSMC + NN-FISMC")
            _robust_limits(ax, tu, res.u[0, :, i], unit=units[i])
    else:
        axes[0].text(0.5, 0.5, "NN-BFTSMC + NN-FISMC not available", transform=axes[0].transAxes,
                     ha="center")
    for ax, lab in zip(axes, labels):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    _title(fig, "Fig. 6 — control inputs of the proposed pair (NN-BFTSMC + NN-FISMC)", variant,
           "other pairings' effort and chattering: see metrics.md")
    fig._quadsmc_top = 1.0 - 0.75 / fig.get_figheight()
    return _finish(fig, Path(out_dir) / "fig6")


def trajectory3d(runs, variant: str, out_dir) -> list[Path]:
    """The 3-D paths of every pairing in ``runs`` with the reference as written.

    The legend lists the pairings in study order, then the reference and the start and end
    markers (one entry each); ends are drawn on top, edged in black, over thinner paths.
    """
    from matplotlib.lines import Line2D

    plt = _pyplot()
    fig = plt.figure(figsize=(9, 7.5))
    ax = fig.add_subplot(projection="3d")
    handles = []
    ends = []
    first = None
    for p, r in runs.items():
        if r is None:
            continue
        first = first or r
        pos, _, att = p.partition("+")
        name = f"{DISPLAY.get(pos, pos)} + {DISPLAY.get(att, att)}"
        t, xs = _thin(r.t, r.x[0])
        (line,) = ax.plot(xs[:, 0], xs[:, 1], xs[:, 2], color=_PAIR_COLORS.get(p), lw=0.9,
                          alpha=0.8, label=name)
        handles.append(line)
        ends.append((r.x[0, -1, :3], _PAIR_COLORS.get(p)))
    if first is not None:
        _, rr = _thin(first.t, first.ref_written)
        ax.plot(rr[:, 0], rr[:, 1], rr[:, 2], "k--", lw=1.2)
        ax.scatter(*first.x[0, 0, :3], color="k", s=30, marker="o", depthshade=False)
        for end, color in ends:
            ax.scatter(*end, color=color, s=45, marker="s", edgecolors="k", linewidths=0.8,
                       depthshade=False, zorder=5)
        handles += [Line2D([], [], color="k", ls="--", lw=1.2, label="reference (as written)"),
                    Line2D([], [], color="k", marker="o", ls="", label="start"),
                    Line2D([], [], color="0.6", marker="s", markeredgecolor="k", ls="",
                           label="end of run (pairing's colour)")]
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(handles=handles, fontsize=8, loc="upper left")
    absent = [p for p, r in runs.items() if r is None]
    if absent:
        fig.text(0.99, 0.01, "not available: " + ", ".join(absent), ha="right", fontsize=8)
    _title(fig, "3-D trajectory — all pairings", variant)
    return _finish(fig, Path(out_dir) / "trajectory3d", tight=True)


#: Fig. 7's pairings and panels: pairing → [(truth, estimate signal, channel index, label)].
_FIG7 = {
    "nn-bftsmc+nn-fismc": [("truth.F", "att.F_hat", i, f"F_{c}") for i, c in enumerate("zφθψ")]
    + [("truth.D", "pos.d_hat", i, f"D_{c}") for i, c in enumerate("xy")],
    "adrc-pos+adrc": [("truth.adrc", "att.z3", i, f"f_{c}") for i, c in enumerate("zφθψ")]
    + [("truth.adrc_xy", "pos.z3", i, f"f_{c}") for i, c in enumerate("xy")],
}
_FIG7_UNITS = ["m/s²", "rad/s²", "rad/s²", "rad/s²", "m/s²", "m/s²"]


def fig7(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 7 of one variant: each estimate against its truth (see the module docstring)."""
    from quadsmc.simulation.estimation import WARMUP, estimation_metrics

    plt = _pyplot()
    fig, axes = plt.subplots(6, 2, figsize=(12, 13), sharex=True)
    names = {"nn-bftsmc+nn-fismc": "NN-FISMC F̂ / NN-BFTSMC D̂", "adrc-pos+adrc": "ADRC z3"}
    for col, (pairing, panels) in enumerate(_FIG7.items()):
        res = runs.get(pairing)
        axes[0, col].set_title(names[pairing], fontsize=10)
        for row, (truth, est, i, label) in enumerate(panels):
            ax = axes[row, col]
            ax.set_ylabel(f"{label} [{_FIG7_UNITS[row]}]")
            ax.grid(alpha=0.3)
            if res is None or truth not in res.signals or est not in res.signals:
                ax.text(0.5, 0.5, "not available", transform=ax.transAxes, ha="center")
                continue
            t = res.t[:-1]
            y, yh = res.signals[truth][0, :, i], res.signals[est][0, :, i]
            r2 = (estimation_metrics(t, yh[None], y[None])["est_r2"][0]
                  if t[-1] - t[0] > WARMUP else np.nan)
            ax.plot(*_thin(t, y), color="k", lw=0.9, label="truth")
            ax.plot(*_thin(t, yh), color=COLORS.get(pairing.partition("+")[2], "#1f77b4")
                    if col == 0 else "#17becf", lw=1.0, label=f"estimate, R² = {r2:.3g}")
            ax.axvline(WARMUP, color="0.6", lw=0.6, ls=":")
            ax.legend(fontsize=7.5, loc="upper right")
            both = np.concatenate([y, yh])
            both = both[np.isfinite(both)]
            if both.size:    # the bulk of both traces (0.5–99.5 %), as the other figures
                lo, hi = np.quantile(both, [0.005, 0.995])
                ax.set_ylim(lo - 0.1 * max(hi - lo, 1e-9), hi + 0.1 * max(hi - lo, 1e-9))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    _title(fig, "Fig. 7 — estimates against the truth (SPEC §14.3)", variant,
           "R² after the 2 s warm-up (dotted line); truth from the true plant")
    fig._quadsmc_top = 1.0 - 1.0 / fig.get_figheight()
    return _finish(fig, Path(out_dir) / "fig7")


#: The figures of one variant: name → (drawing function, pairings it needs).
FIGURES = {
    "fig2": (fig2, tuple(ATTITUDE_PAIRINGS.values())),
    "fig3": (fig3, tuple(ATTITUDE_PAIRINGS.values())),
    "fig4": (fig4, tuple(POSITION_PAIRINGS.values())),
    "fig5": (fig5, tuple(POSITION_PAIRINGS.values())),
    "fig6": (fig6, (POSITION_PAIRINGS["nn-bftsmc"],)),
    "trajectory3d": (trajectory3d, tuple(dict.fromkeys([*ATTITUDE_PAIRINGS.values(),
                                                        *POSITION_PAIRINGS.values()]))),
    "fig7": (fig7, tuple(_FIG7)),
}


def draw(name: str, runs, variant: str, out_dir) -> list[Path]:
    """Draw figure ``name`` of :data:`FIGURES` from ``runs`` (pairing → result or None)."""
    fn, needs = FIGURES[name]
    return fn({p: runs.get(p) for p in needs}, variant, out_dir)


def attitude_figures(runs, variant: str, out_dir) -> list[Path]:
    """Figs. 2 and 3 of one variant."""
    return draw("fig2", runs, variant, out_dir) + draw("fig3", runs, variant, out_dir)


def position_figures(runs, variant: str, out_dir) -> list[Path]:
    """Figs. 4, 5, 6 and the 3-D trajectory of one variant."""
    return [p for n in ("fig4", "fig5", "fig6", "trajectory3d") for p in draw(n, runs, variant, out_dir)]
