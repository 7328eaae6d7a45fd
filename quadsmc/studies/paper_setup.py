"""The paper study's variants (SPEC §10) and where each pairing's gains come from.

Shared by the study (:mod:`quadsmc.studies.paper`) and the estimator ablation."""


from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path

from quadsmc.report.claims import (PAIRINGS, pairing_parts)

__all__ = ["VARIANTS", "GAIN_MODES", "study_scenarios", "unavailable_pairings", "tuned_gains", "gain_sources"]


#: The scenario variants of SPEC §10, in report order.
VARIANTS = ("paper-literal", "paper-shaped", "paper-xy-strong")


#: ``--gains``: the controllers' defaults (paper gains for the paper's laws), the tuned files,
#: or ``learning``: the paper's gains but NN-FISMC's adaptation rates for which its estimates
#: follow the truth (``quadsmc/gains/learning/``, ``docs/estimation.md``).
GAIN_MODES = ("paper", "tuned", "learning")


def study_scenarios(duration: float | None = None):
    """The three variants as :class:`~quadsmc.Scenario` objects, optionally shortened."""
    from quadsmc.scenario.files import load_scenario

    out = []
    for name in VARIANTS:
        sc = load_scenario(name)
        if duration is not None:
            sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
                update={"duration": float(duration)})})
        out.append(sc)
    return out


def unavailable_pairings(pairings: Sequence[str] = PAIRINGS) -> dict[str, str]:
    """Pairings that cannot run, with the reason (a part not registered)."""
    from quadsmc.controllers import registered

    known = {(n, k) for n, k, _ in registered()}
    out = {}
    for p in pairings:
        pos, att = pairing_parts(p)
        missing = [n for n, k in ((pos, "position"), (att, "attitude")) if (n, k) not in known]
        if missing:
            out[p] = f"not available ({', '.join(missing)} not registered)"
    return out


def _gains_dir() -> Path:
    return Path(str(resources.files("quadsmc").joinpath("gains")))


def tuned_gains(part: str, kind: str, gains_dir: Path | None = None) -> tuple[dict, Path]:
    """The tuned gains of one controller from ``quadsmc/gains/<part>.toml``.

    The file may hold the gains as a scenario fragment (``[controller.position]`` or
    ``[controller.attitude]``, for the scenario ``include`` mechanism), under ``[gains]``,
    or as top-level keys.

    Raises
    ------
    ValueError
        If the file is missing or unreadable (the CLI exits with status 2).
    """
    from quadsmc.limits import read_input_file

    path = (gains_dir or _gains_dir()) / f"{part}.toml"
    if not path.exists():
        raise ValueError(f"--gains tuned: {path} is missing; expected the tuned gains of "
                         f"{part!r} (run the tuner first, or use --gains paper)")
    try:
        data = tomllib.loads(read_input_file(path, "--gains tuned: gains file"))
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ValueError(f"--gains tuned: {path}: cannot read ({exc})") from None
    ctrl = data.get("controller")
    if isinstance(ctrl, dict):
        sub = ctrl.get(kind) or ctrl.get("gains")
        if isinstance(sub, dict):
            return dict(sub), path
    if isinstance(data.get("gains"), dict):
        return dict(data["gains"]), path
    return {k: v for k, v in data.items() if not isinstance(v, dict)}, path


def gain_sources(mode: str, pairings: Sequence[str] = PAIRINGS,
                 gains_dir: Path | None = None) -> tuple[dict[str, dict], dict[str, str]]:
    """Gains per pairing (``{"position": …, "attitude": …}``) and a description per controller.

    ``mode = "paper"``: every controller's defaults (the paper's gains for NN-FISMC and
    NN-BFTSMC, the documented defaults for the baselines). ``"tuned"``: every controller's
    file in ``quadsmc/gains``. ``"learning"``: as ``paper``, but a controller with a file in
    ``quadsmc/gains/learning`` (NN-FISMC) takes it.

    Raises
    ------
    ValueError
        Unknown mode, or (tuned) a missing gains file.
    """
    if mode not in GAIN_MODES:
        raise ValueError(f"--gains = {mode!r}: expected one of {', '.join(GAIN_MODES)}")
    per_pairing: dict[str, dict] = {}
    source: dict[str, str] = {}
    for p in pairings:
        pos, att = pairing_parts(p)
        g = {"position": {}, "attitude": {}}
        for part, kind in ((pos, "position"), (att, "attitude")):
            learning = _gains_dir() / "learning" / f"{part}.toml"
            if mode == "learning" and learning.exists():
                g[kind], _ = tuned_gains(part, kind, learning.parent)
                source[part] = f"learning set: quadsmc/gains/learning/{learning.name}"
            elif mode in ("paper", "learning"):
                source[part] = ("paper gains (controller defaults)" if part in ("nn-fismc", "nn-bftsmc")
                                else "documented defaults (no paper gains)")
            else:
                g[kind], path = tuned_gains(part, kind, gains_dir)
                where = (f"quadsmc/gains/{path.name}" if path.parent == _gains_dir() else str(path))
                source[part] = f"tuned: {where}"
        per_pairing[p] = g
    return per_pairing, source


def _with_controller(sc, pairing: str, gains: Mapping[str, dict]):
    ctrl = sc.controller.model_copy(update={"name": pairing, "gains": {},
                                            "position": dict(gains.get("position", {})),
                                            "attitude": dict(gains.get("attitude", {}))})
    return sc.model_copy(update={"controller": ctrl})
