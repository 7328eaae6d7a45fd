"""Figures of runs: states against references and inputs. Simulation code never draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_run", "save_figure", "write_image"]

_LABELS = {
    "x": "x [m]", "y": "y [m]", "z": "z [m]",
    "phi": "φ [rad]", "theta": "θ [rad]", "psi": "ψ [rad]",
    "u1": "u1 [N]", "u2": "u2 [N]", "u3": "u3 [N]", "u4": "u4 [N·m]",
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def write_image(fig, path, fmt: str, dpi: float, bbox_inches=None) -> None:
    """Save ``fig`` to ``path`` as ``fmt``; a PNG is reduced to a 256-colour palette.

    Line plots use far fewer than 256 colours apart from anti-aliasing, so the palette keeps
    them visually unchanged (no dithering) at about 40 % of the RGBA file's size.
    """
    if fmt != "png":
        fig.savefig(path, format=fmt, dpi=dpi, bbox_inches=bbox_inches)
        return
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches=bbox_inches)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                   dither=Image.Dither.NONE).save(path, format="png", optimize=True)


def save_figure(fig, path, formats=("png",)) -> list[Path]:
    """Save ``fig`` atomically next to ``path`` in each format; returns the written paths."""
    from quadsmc.integrity import atomic_write

    written = []
    for fmt in formats:
        target = Path(path).with_suffix(f".{fmt}")
        atomic_write(target, lambda tmp, fmt=fmt: write_image(fig, tmp, fmt, 120, "tight"))
        written.append(target)
    return written


def _plant_note(plant: dict) -> str:
    """`` — on RotorPy (vehicle), wind …`` for a run that did not fly quadsmc's own model."""
    if not plant or plant.get("name") in (None, "quadsmc"):
        return ""
    wind = plant.get("wind") or "none"
    return f" — on {plant['name']} ({plant.get('vehicle', '?')}), wind {wind}"


def plot_run(result, path=None, member: int = 0, formats=("png",)):
    """States against references (left) and inputs (right) of one batch member.

    Returns the matplotlib figure; with ``path``, also saves it (atomically).
    """
    plt = _pyplot()
    t = result.t
    x = result.x[member]
    fig, axes = plt.subplots(4, 3, figsize=(13, 9), sharex=True)
    att_ref = result.signals.get("att_ref")
    att_raw = result.signals.get("att_ref_raw")
    pick = (lambda a: a[:, member]) if result.ref.r.ndim == 3 else (lambda a: a)  # noqa: E731
    written, given = pick(result.ref_written), pick(result.ref.r)
    for i, ch in enumerate(("x", "y", "z", "phi", "theta", "psi")):
        ax = axes[i % 3, i // 3] if i < 3 else axes[i - 3, 1]
        ax.plot(t, x[:, i], label="actual")
        if ch in ("x", "y", "z", "psi"):
            j = ("x", "y", "z", "psi").index(ch)
            ax.plot(t, written[:, j], "k--", lw=1.0, label="reference (as written)")
            if not np.array_equal(written[:, j], given[:, j]):
                ax.plot(t, given[:, j], ":", color="0.35", label="prefiltered (flown)")
        else:
            j = 0 if ch == "phi" else 1
            if att_raw is not None:
                ax.plot(t[:-1], att_raw[member, :, j], "k--", lw=1.0, label="command (9)")
            if att_ref is not None:
                ax.plot(t[:-1], att_ref[member, :, j], ":", color="0.35",
                        label="command, filtered" if att_raw is not None else "command")
        ax.set_ylabel(_LABELS[ch])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for i in range(4):
        ax = axes[i, 2]
        ax.plot(t[:-1], result.u[member, :, i], lw=0.8)
        ax.set_ylabel(_LABELS[f"u{i + 1}"])
        ax.grid(alpha=0.3)
    speed = np.linalg.norm(x[:, 6:9], axis=1)
    axes[3, 0].plot(t, speed)
    axes[3, 0].set_ylabel("speed [m/s]")
    axes[3, 0].grid(alpha=0.3)
    axes[3, 1].axis("off")
    axes[3, 1].text(0.0, 0.5, f"controller: {result.controller}\nstatus: {result.message}",
                    fontsize=9, va="center")
    for ax in (axes[3, 0], axes[2, 1], axes[3, 2]):
        ax.set_xlabel("t [s]")
        ax.tick_params(labelbottom=True)
    fig.suptitle(f"{result.meta.get('scenario', {}).get('name', '')} — {result.controller}"
                 + _plant_note(result.meta.get("plant", {})))
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, formats)
        plt.close(fig)
    return fig
