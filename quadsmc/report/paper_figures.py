"""The paper's Figs. 2–6 and a 3-D trajectory, drawn from the study's results (SPEC §10).

- Fig. 2: z, φ, θ, ψ of the attitude/altitude comparison (NN-FISMC, FSMC, RISE, each under
  the NN-BFTSMC outer loop) against their desired values. z_d and ψ_d are common; φ_d and θ_d
  are each controller's own (filtered) command from the outer loop, drawn dotted in its colour.
- Fig. 3: the errors of Fig. 2 (roll/pitch against the filtered commands, SPEC §11).
- Fig. 4: x and y of the position comparison (NN-BFTSMC, NN-PD-SMC, ABFTSMC, each over
  NN-FISMC) against the desired (prefiltered in the shaped variant, with the raw step dotted).
- Fig. 5: the errors of Fig. 4.
- Fig. 6: the inputs u1…u4 of the proposed pair only (NN-BFTSMC + NN-FISMC): overlaying five
  chattering input traces makes every one unreadable; the baselines' effort and chattering are
  in the metrics tables. Axis limits follow the bulk of each signal (0.5–99.5 % quantiles after
  the first 0.2 s); a larger initial peak is written on the axis rather than squashing it.
- ``trajectory3d``: the paths of all pairings with the reference.

Lines are decimated for drawing (at most ~2500 points per line; the inputs keep each bucket's
minimum and maximum so chattering stays visible). Every function returns the written paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .claims import ATTITUDE_PAIRINGS, DISPLAY, POSITION_PAIRINGS
from .figures import _pyplot, write_image

__all__ = ["fig2", "fig3", "fig4", "fig5", "fig6", "trajectory3d", "draw", "FIGURES",
           "attitude_figures", "position_figures", "FORMATS", "COLORS"]

#: Formats every figure is written in.
FORMATS = ("png", "svg")
#: One colour per law, the proposed ones red; the same in every figure.
COLORS = {"nn-fismc": "#d62728", "fsmc": "#1f77b4", "rise": "#2ca02c",
          "nn-bftsmc": "#d62728", "nn-pd-smc": "#9467bd", "abftsmc": "#ff7f0e"}
_PAIR_COLORS = {"nn-bftsmc+nn-fismc": "#d62728", "nn-bftsmc+fsmc": "#1f77b4",
                "nn-bftsmc+rise": "#2ca02c", "nn-pd-smc+nn-fismc": "#9467bd",
                "abftsmc+nn-fismc": "#ff7f0e"}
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
    """One legend for the whole figure, under the title (unique labels of every axes)."""
    seen = {}
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    for h in extra:
        seen.setdefault(h.get_label(), h)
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
    from ..results import atomic_write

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
        ax.text(0.01, 0.97, f"peak |u| = {peak:.3g}{unit} (clipped)", transform=ax.transAxes,
                fontsize=7, va="top", color="0.3")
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


def fig2(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 2 of one variant: z, φ, θ, ψ of the attitude comparison against desired.

    Parameters
    ----------
    runs : dict
        Pairing name → :class:`~quadsmc.SimResult` (single member) or None if not available.
    variant : str
        Scenario name, for the title.
    out_dir : path
        Folder of ``fig2.png`` and ``fig2.svg``.
    """
    plt = _pyplot()
    present, missing = _att_present(runs)
    chans = _ATT_CHANNELS
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    ref_done = False
    for law, p, res in present:
        t = res.t
        att = res.signals.get("att_ref")
        for ax, (ch, i, lab) in zip(axes, chans):
            ax.plot(*_thin(t, res.x[0, :, i]), color=COLORS[law], lw=1.2, label=DISPLAY[law])
            if ch in ("phi", "theta") and att is not None:
                ax.plot(*_thin(t[:-1], att[0, :, i - 3]), color=COLORS[law], lw=0.9, ls=":")
            ax.set_ylabel(lab)
        if not ref_done:
            axes[0].plot(*_thin(t, res.ref.r[:, 2]), "k--", lw=1.0, label="desired $z_d$")
            axes[3].plot(*_thin(t, res.ref.r[:, 3]), "k--", lw=1.0, label="desired $ψ_d$")
            ref_done = True
    from matplotlib.lines import Line2D

    for ax in axes:
        ax.grid(alpha=0.3)
    extra = [Line2D([], [], color="0.3", ls=":", lw=1.0,
                    label="desired φ_d, θ_d: each law's filtered command, dotted in its colour")]
    _shared_legend(fig, axes, extra)
    axes[-1].set_xlabel("t [s]")
    _missing_note(axes[0], missing)
    _title(fig, "Fig. 2 — altitude and attitude: NN-FISMC vs FSMC vs RISE (under NN-BFTSMC)",
           variant)
    return _finish(fig, Path(out_dir) / "fig2")


def _error_figure(present, missing, channels, title, variant, path, height):
    """Errors of each law over ``channels`` (``(name, y-label)``), one panel each."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(channels), 1, figsize=(10, height), sharex=True)
    for law, p, res in present:
        errs = res.errors()
        for ax, (ch, _) in zip(axes, channels):
            ax.plot(*_thin(res.t, errs[ch][0]), color=COLORS[law], lw=1.1, label=DISPLAY[law])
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
    """Fig. 3 of one variant: the errors of Fig. 2 (arguments as :func:`fig2`)."""
    present, missing = _att_present(runs)
    channels = [("z", "$e_{z}$ [m]"), ("phi", "$e_{φ}$ [rad]"), ("theta", "$e_{θ}$ [rad]"),
                ("psi", "$e_{ψ}$ [rad]")]
    return _error_figure(present, missing, channels,
                         "Fig. 3 — altitude and attitude errors (φ, θ against the filtered commands)",
                         variant, Path(out_dir) / "fig3", 10)


def fig4(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 4 of one variant: x, y of the position comparison against desired."""
    plt = _pyplot()
    present, missing = _pos_present(runs)
    any_res = next((r for r in runs.values() if r is not None), None)
    step_targets = any_res.step_channels() if any_res is not None else {}
    shaped = bool((any_res.meta.get("scenario", {}).get("reference", {}) or {})
                  .get("prefilter_omega")) if any_res is not None else False

    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for law, p, res in present:
        for ax, i in zip(axes, (0, 1)):
            ax.plot(*_thin(res.t, res.x[0, :, i]), color=COLORS[law], lw=1.3, label=DISPLAY[law])
    if any_res is not None:
        for ax, i, ch in zip(axes, (0, 1), ("x", "y")):
            ax.plot(*_thin(any_res.t, any_res.ref.r[:, i]), "k--", lw=1.0,
                    label=f"desired ${ch}_d$" + (" (prefiltered)" if shaped else ""))
            if shaped and ch in step_targets:
                ax.axhline(step_targets[ch], color="0.4", ls=":", lw=0.9, label=f"step {ch} = "
                           f"{step_targets[ch]:g} m")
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
                         "Fig. 5 — horizontal position errors", variant, Path(out_dir) / "fig5", 7)


def fig6(runs, variant: str, out_dir) -> list[Path]:
    """Fig. 6 of one variant: the inputs of the proposed pair (see the module docstring)."""
    from ..paper import PROPOSED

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
    """The 3-D paths of every pairing in ``runs`` with the reference."""
    plt = _pyplot()
    fig = plt.figure(figsize=(9, 7.5))
    ax = fig.add_subplot(projection="3d")
    ref_drawn = False
    for p, r in runs.items():
        if r is None:
            continue
        pos = p.partition("+")[0]
        att = p.partition("+")[2]
        name = f"{DISPLAY.get(pos, pos)} + {DISPLAY.get(att, att)}"
        t, xs = _thin(r.t, r.x[0])
        ax.plot(xs[:, 0], xs[:, 1], xs[:, 2], color=_PAIR_COLORS.get(p), lw=1.2, label=name)
        ax.scatter(*xs[-1, :3], color=_PAIR_COLORS.get(p), s=18, marker="s")
        if not ref_drawn:
            _, rr = _thin(r.t, r.ref.r)
            ax.plot(rr[:, 0], rr[:, 1], rr[:, 2], "k--", lw=1.2, label="reference")
            ax.scatter(*r.x[0, 0, :3], color="k", s=25, marker="o", label="start")
            ref_drawn = True
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8, loc="upper left", title="■ end of run", title_fontsize=7)
    absent = [p for p, r in runs.items() if r is None]
    if absent:
        fig.text(0.99, 0.01, "not available: " + ", ".join(absent), ha="right", fontsize=8)
    _title(fig, "3-D trajectory — all pairings", variant)
    return _finish(fig, Path(out_dir) / "trajectory3d", tight=True)


#: The figures of one variant: name → (drawing function, pairings it needs).
FIGURES = {
    "fig2": (fig2, tuple(ATTITUDE_PAIRINGS.values())),
    "fig3": (fig3, tuple(ATTITUDE_PAIRINGS.values())),
    "fig4": (fig4, tuple(POSITION_PAIRINGS.values())),
    "fig5": (fig5, tuple(POSITION_PAIRINGS.values())),
    "fig6": (fig6, (POSITION_PAIRINGS["nn-bftsmc"],)),
    "trajectory3d": (trajectory3d, tuple(dict.fromkeys([*ATTITUDE_PAIRINGS.values(),
                                                        *POSITION_PAIRINGS.values()]))),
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
