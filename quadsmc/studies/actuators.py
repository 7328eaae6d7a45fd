"""Every controller on real actuators: the acceptance table.

:func:`acceptance` flies the rotor scenarios (``paper-rotors``, ``step-1m`` raw and
prefiltered, ``hover-gusts``, ``circle``) with each built-in vehicle controller on our plant
(rotors, 20 ms lag) and on RotorPy's hummingbird and crazyflie, with the scenarios' defaults
(``auto`` gains, anti-windup on), and checks the acceptance lines:

- 0 divergences and saturation on < 2 % of steps, every cell;
- the paper's pair settles the 1 m step (x, 2 % band) within 3 s, every plant and both forms;
- its position RMSE in gusts at most 1.25 × ``se3``'s on the same plant.

:func:`fly` flies and measures one cell (a :class:`Cell`), :func:`judge` lists the lines a
cell fails. :func:`merged_acceptance` re-judges a table with some rows re-run
(``quadsmc actuators --part acceptance --controllers … --merge``).
:func:`write_doc` puts each table (this one, and the diagnosis tables of
:mod:`quadsmc.studies.actuator_diagnosis`) into its section of a Markdown file between
markers; the command is ``quadsmc actuators``, which writes ``OUT/actuators.md``.

Nothing here is tuned: each cell is one simulation with the scenario's own settings.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

__all__ = ["CONTROLLERS", "SCENARIOS", "PLANTS", "PAPER_PAIR", "Cell", "fly", "acceptance",
           "judge", "acceptance_markdown", "check_controllers", "parse_acceptance",
           "merge_cells", "read_section", "merged_acceptance", "write_doc"]

#: The vehicle controllers of the acceptance: the paper's pair, the two other attitude laws
#: under NN-BFTSMC, the two other position laws over NN-FISMC, the PID cascade (pid-pos over
#: pid-att), SE3, the practitioners' five as the benchmark flies them (ADRC on both halves,
#: INDI under the PID position loop, L1-adaptive SE3, adaptive geometric control, the position
#: MPC over INDI), the learned residual over pid, then the nonlinear MPC and its L1
#: augmentation. Together they cover every registered whole-vehicle controller and every
#: registered law.
CONTROLLERS = ("nn-bftsmc+nn-fismc", "nn-bftsmc+fsmc", "nn-bftsmc+rise", "nn-pd-smc+nn-fismc",
               "abftsmc+nn-fismc", "pid", "se3", "adrc-pos+adrc", "pid-pos+indi", "l1-se3",
               "geo-a", "mpc-pos+indi", "learned-pid", "mpc", "l1-mpc")
PAPER_PAIR = "nn-bftsmc+nn-fismc"
SCENARIOS = ("paper-rotors", "step-1m", "step-1m-prefiltered", "hover-gusts", "circle")
PLANTS = ("quadsmc", "hummingbird", "crazyflie")
STEP_SCENARIOS = ("step-1m", "step-1m-prefiltered")
MAX_SATURATED = 0.02
MAX_SETTLING = 3.0
MAX_GUST_RATIO = 1.25


@dataclasses.dataclass
class Cell:
    """One flight's figures: ``saturated`` fraction of steps, ``settling`` time of x (s, NaN
    never), ``pos_rmse`` (m, RMS of the 3-D position error), the auto-gain ``limits``,
    ``last_saturated`` the start of the last saturated step (s, NaN: none), ``flown`` the
    flight's length (s), ``rotorpy_dt`` RotorPy's step when it was set, ``overshoot`` x's
    overshoot (% of the step, NaN: no step) and ``x_final`` x − x_ref at the end (m)."""

    scenario: str
    controller: str
    plant: str
    diverged: bool
    diverged_at: float
    reason: str
    saturated: float
    settling: float
    pos_rmse: float
    limits: str = ""
    last_saturated: float = math.nan
    flown: float = math.nan
    rotorpy_dt: float | None = None
    overshoot: float = math.nan
    x_final: float = math.nan


def _shorten(sc, duration):
    if duration is None:
        return sc
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": min(duration, sc.simulation.duration)})})


def _regrid(sc, dt):
    """``sc`` with plant step ``dt`` and the control step kept (as near as whole steps allow)."""
    sim = sc.simulation
    every = max(1, int(round(sim.control_dt / dt)))
    return sc.model_copy(update={"simulation": sim.model_copy(
        update={"dt": float(dt), "control_every": every})})


def fly(scenario, controller: str, plant: str = "quadsmc", duration: float | None = None,
        rotorpy_dt: float | None = None, rotorpy_engine: str = "rotorpy") -> Cell:
    """Fly one cell and measure it (the scenario's own settings; ``duration`` shortens it).

    Parameters
    ----------
    scenario : str or Scenario
    controller : str
    plant : {"quadsmc", "hummingbird", "crazyflie"}
    duration : float, optional
    rotorpy_dt : float, optional
        RotorPy's plant step, s (the control step kept where it is a multiple; RotorPy's
        integrator is adaptive within each step): RotorPy costs ~1.5 ms per step.
    rotorpy_engine : {"rotorpy", "compiled"}
        How RotorPy's vehicles are stepped: RotorPy's own ``Multirotor.step`` (the default:
        an independent simulator), or its compiled port (agrees to rounding, docs/rotorpy.md).
    """
    import importlib

    from quadsmc.model.autogains import loop_bandwidths
    from quadsmc.scenario.files import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    sc = _shorten(sc, duration)
    sim = importlib.import_module("quadsmc.simulation.loop")
    wanted = ("att_ref", "tilt_limited", "rotor_saturated", "u_alloc")
    if plant == "quadsmc":
        res = sim.simulate(sc, controller, log_signals=wanted, plant="quadsmc")
        flown = sc
    else:
        from quadsmc.plants.rotorpy import RotorPy
        if rotorpy_dt is not None:
            sc = _regrid(sc, rotorpy_dt)
        rotorpy = RotorPy(plant, engine=rotorpy_engine)
        res = sim.simulate(sc, controller, log_signals=True, plant=rotorpy)
        flown = rotorpy.scenario(sc)
    limits = ""
    if flown.gain_mode() == "auto":
        bw = loop_bandwidths(flown.nominal_params(),
                             flown.simulation.control_dt,
                             float(np.deg2rad(flown.actuators.tilt_max_deg)),
                             flown.controller.bandwidth)
        limits = (f"att {bw.att:.1f} ({bw.why['att']}), pos {bw.pos:.2f} ({bw.why['pos']}) rad/s")
    cell = _cell(sc.name, controller, plant, res, limits)
    cell.rotorpy_dt = rotorpy_dt if plant != "quadsmc" else None
    return cell


def _cell(scenario: str, controller: str, plant: str, res, limits: str = "") -> Cell:
    m = res.metrics().set_index(["channel", "metric"])["value"]
    rmse = math.sqrt(sum(float(m[(c, "rmse")]) ** 2 for c in ("x", "y", "z")))
    sat = np.flatnonzero(np.asarray(res.saturated)[0])
    last = float(res.t[sat[-1]]) if sat.size else math.nan
    ref = np.asarray(res.ref_written)
    x_ref = ref[-1, 0] if ref.ndim == 2 else ref[-1, 0, 0]
    return Cell(scenario, controller, plant, bool(res.diverged[0]), float(res.diverged_at[0]),
                res.diverged_reason[0], float(res.saturated.mean()),
                float(m.get(("x", "settling_time"), np.nan)), rmse, limits, last,
                float(res.t[-1] - res.t[0]), overshoot=float(m.get(("x", "overshoot"), np.nan)),
                x_final=float(res.x[0, -1, 0] - x_ref))


def acceptance(scenarios=SCENARIOS, controllers=CONTROLLERS, plants=PLANTS,
               duration: float | None = None, progress=None,
               rotorpy_dt: float | None = None, rotorpy_engine: str = "rotorpy") -> list[Cell]:
    """Every cell of the acceptance table, in the given order (``rotorpy_engine``: :func:`fly`)."""
    cells = []
    for plant in plants:
        for scn in scenarios:
            for c in controllers:
                cells.append(fly(scn, c, plant, duration, rotorpy_dt, rotorpy_engine))
                if progress is not None:
                    progress(cells[-1])
    return cells


def judge(cells: list[Cell]) -> list[tuple[Cell, list[str]]]:
    """The failed lines of each cell (an empty list: the cell passes every line)."""
    se3 = {(c.scenario, c.plant): c.pos_rmse for c in cells if c.controller == "se3"}
    out = []
    for c in cells:
        bad = []
        if c.diverged:
            bad.append(f"diverged at {c.diverged_at:.2f} s ({c.reason})")
        if c.saturated >= MAX_SATURATED:
            bad.append(f"saturated {100 * c.saturated:.1f} % of steps (>= 2 %)")
        if c.controller == PAPER_PAIR and c.scenario in STEP_SCENARIOS and not (
                c.settling <= MAX_SETTLING):
            bad.append("x never settles" if not np.isfinite(c.settling)
                       else f"x settles in {c.settling:.2f} s (> 3 s)")
        if c.controller == PAPER_PAIR and c.scenario == "hover-gusts":
            ref = se3.get((c.scenario, c.plant))
            if ref is not None and not c.pos_rmse <= MAX_GUST_RATIO * ref:
                bad.append(f"gust RMSE {c.pos_rmse / ref:.2f} x se3's (> 1.25)")
        out.append((c, bad))
    return out


def _escape(text: str) -> str:
    """``text`` with its ``|`` escaped for a Markdown table cell."""
    return text.replace("|", "\\|")


def _fmt(v, spec):
    return "never" if not np.isfinite(v) else format(v, spec)


def acceptance_markdown(cells: list[Cell], command: str, made_by: str | None = None) -> str:
    """The acceptance table as Markdown: one row per cell, the failed lines spelled out;
    ``made_by`` replaces the opening "Made by `command`." (a merged table's provenance)."""
    se3 = {(c.scenario, c.plant): c.pos_rmse for c in cells if c.controller == "se3"}
    lines = [made_by or f"Made by `{command}`.", "",
             "| plant | scenario | controller | diverged | saturated % | x settling s | "
             "pos RMSE m | ÷ se3 | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for c, bad in judge(cells):
        ratio = c.pos_rmse / se3[(c.scenario, c.plant)] if (c.scenario, c.plant) in se3 else np.nan
        div = f"at {c.diverged_at:.2f} s" if c.diverged else "no"
        lines.append(f"| {c.plant} | {c.scenario} | {c.controller} | {div} | "
                     f"{100 * c.saturated:.2f} | {_fmt(c.settling, '.2f')} | "
                     f"{_fmt(c.pos_rmse, '.3f')} | {_fmt(ratio, '.2f')} | "
                     f"{'pass' if not bad else 'FAIL: ' + _escape('; '.join(bad))} |")
    limits = {(c.plant, c.scenario): c.limits for c in cells if c.limits}
    lines += ["", "Loop bandwidths the `auto` rule chose, and what limited them:", ""]
    for (plant, scn), text in limits.items():
        lines.append(f"- {plant}, {scn}: {text}")
    fails = sum(bool(b) for _, b in judge(cells))
    lines += ["", f"{len(cells) - fails} of {len(cells)} cells pass every line."]
    return "\n".join(lines)


def check_controllers(names) -> tuple[str, ...]:
    """``names`` if each is a vehicle controller or ``POSITION+ATTITUDE`` pairing that builds
    on the acceptance's scenarios; otherwise ``ValueError`` naming ``--controllers``.

    >>> check_controllers(["se3", "pid-pos+indi"])
    ('se3', 'pid-pos+indi')
    """
    from quadsmc.scenario.files import load_scenario
    from quadsmc.simulation.loop import build_controller

    names = tuple(n.strip() for n in names)
    if not names or not all(names):
        raise ValueError(f"--controllers {','.join(names)!r}: expected one or more "
                         "comma-separated controller names")
    sc = load_scenario(SCENARIOS[1])
    for n in names:
        try:
            build_controller(sc, n)
        except ValueError as exc:
            raise ValueError(f"--controllers {n!r}: {exc}") from None
    return names


def _parse_float(text: str) -> float:
    return math.inf if text == "never" else float(text)


def parse_acceptance(text: str) -> tuple[list[Cell], str]:
    """The cells and the provenance sentence of an acceptance section written by
    :func:`acceptance_markdown` (the figures at the table's printed precision; the auto
    rule's bandwidths back in ``Cell.limits``).

    Returns
    -------
    (list of Cell, str)
    """
    import re

    made_by, cells, limits = "", [], {}
    for line in text.splitlines():
        if line.startswith("Made by "):
            made_by = line
        elif line.startswith("| ") and not line.startswith("| plant "):
            f = re.split(r"(?<!\\)\|", line.strip()[1:-1])
            plant, scn, ctrl, div, sat, settle, rmse, _ = (x.strip() for x in f[:8])
            verdict = "|".join(f[8:]).strip().replace("\\|", "|")  # unescaped | in a reason
            why = re.search(r"diverged at [0-9.]+ s \((.*?)\)(;|$)", verdict)
            cells.append(Cell(scn, ctrl, plant, div != "no",
                              float(div.split()[1]) if div != "no" else math.nan,
                              why.group(1) if why else "ran to the end", float(sat) / 100,
                              _parse_float(settle), _parse_float(rmse)))
        elif line.startswith("- ") and ": " in line and ", " in line.split(": ", 1)[0]:
            where, what = line[2:].split(": ", 1)
            limits[tuple(where.split(", ", 1))] = what
    for c in cells:
        c.limits = limits.get((c.plant, c.scenario), "")
    return cells, made_by


def merge_cells(old: list[Cell], new: list[Cell]) -> list[Cell]:
    """``old`` with each cell of the same (plant, scenario, controller) replaced by the one in
    ``new`` and the others of ``new`` added; ordered by plant, scenario and controller as in
    :data:`PLANTS`, :data:`SCENARIOS`, :data:`CONTROLLERS` (others after them)."""
    key = lambda c: (c.plant, c.scenario, c.controller)  # noqa: E731
    merged = {key(c): c for c in old}
    merged.update({key(c): c for c in new})
    rank = lambda seq, v: seq.index(v) if v in seq else len(seq)  # noqa: E731
    return sorted(merged.values(), key=lambda c: (rank(PLANTS, c.plant),
                                                  rank(SCENARIOS, c.scenario),
                                                  rank(CONTROLLERS, c.controller)))


def read_section(path: Path, section: str) -> str | None:
    """The text between the markers of ``section`` in ``path`` (see :func:`write_doc`), or
    ``None`` when the file or the markers are missing."""
    path = Path(path)
    doc = path.read_text() if path.exists() else ""
    begin, end = f"<!-- begin {section} -->", f"<!-- end {section} -->"
    if begin not in doc or end not in doc:
        return None
    return doc[doc.index(begin) + len(begin):doc.index(end)].strip("\n")


def merged_acceptance(doc: Path, cells: list[Cell], command: str) -> str:
    """The acceptance section of ``doc`` with ``cells`` merged in (:func:`merge_cells`),
    every line judged again over the merged table (the gust line against se3's row, re-run
    or kept), its provenance extended by ``command``.

    Raises
    ------
    ValueError
        ``doc`` has no acceptance table to merge into.
    """
    text = read_section(doc, "acceptance")
    if text is None:
        raise ValueError(f"--merge: {doc} has no acceptance section to merge into; expected "
                         "one written by `quadsmc actuators --part acceptance`")
    old, made_by = parse_acceptance(text)
    ctrls = ", ".join(dict.fromkeys(c.controller for c in cells))
    plants = ", ".join(dict.fromkeys(c.plant for c in cells))
    made_by = (made_by.rstrip(".") if made_by else "Made by an earlier run") + (
        f"; the rows of {ctrls} on {plants} by `{command}` (the other rows kept as printed)."
        if cells else ".")
    return acceptance_markdown(merge_cells(old, cells), command, made_by)


def write_doc(path: Path, section: str, text: str) -> Path:
    """Replace the text between ``<!-- begin SECTION -->`` and ``<!-- end SECTION -->`` in
    ``path`` (atomically); append the section when the markers are missing, and create the
    file and its folder when they are."""
    from quadsmc.integrity import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = path.read_text() if path.exists() else ""
    begin, end = f"<!-- begin {section} -->", f"<!-- end {section} -->"
    block = f"{begin}\n{text}\n{end}"
    if begin in doc and end in doc:
        doc = doc[:doc.index(begin)] + block + doc[doc.index(end) + len(end):]
    else:
        doc = doc.rstrip("\n") + ("\n\n" if doc else "") + block + "\n"
    atomic_write(path, lambda p: Path(p).write_text(doc))
    return path
