"""The real-actuator diagnosis: the acceptance's failures taken apart, one factor at a time.

:func:`diagnosis` is the first ablation: from the configuration that fails
(``paper-shaped`` on rotors with τ_m = 20 ms and the paper's gains), one factor switched at a
time.
:func:`crazyflie_diagnosis` takes the crazyflie's failures (RISE everywhere, PID on
``paper-rotors``) apart the same way, :func:`adrc_diagnosis` and :func:`l1_diagnosis` those of
ADRC and L1-se3, :func:`pair_diagnosis` the paper's pair on the crazyflie's prefiltered step,
each through :func:`one_factor` (:func:`zero_start`, ADRC's earlier observer start, is one
of its factors); :func:`factor_markdown` writes such a table.

A cell is the acceptance's :class:`~quadsmc.studies.actuators.Cell`; ``quadsmc actuators
--part diagnosis|crazyflie|adrc|l1|pair`` writes each table into its section of
``OUT/actuators.md`` (:func:`~quadsmc.studies.actuators.write_doc`).

Nothing here is tuned: each cell is one simulation with the scenario's own settings and the
row's change.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.studies.actuators import (CONTROLLERS, PAPER_PAIR, Cell, _cell, _fmt, _shorten, fly,
                                       judge)

__all__ = ["DIAGNOSED", "ABLATION", "diagnosis", "diagnosis_markdown", "CRAZYFLIE_ROWS",
           "crazyflie_diagnosis", "crazyflie_markdown", "ADRC_ROWS", "adrc_diagnosis",
           "zero_start", "one_factor", "factor_markdown", "L1_ROWS", "l1_diagnosis",
           "PAIR_SCENARIOS", "pair_rows", "pair_diagnosis", "pair_markdown"]

#: The controllers the diagnosis ablation and its tables were made with (the first seven).
DIAGNOSED = CONTROLLERS[:7]

#: The first ablation: the failing configuration (name, change from
#: ``paper-shaped``) and one factor switched at a time.
ABLATION = (
    ("failing case: paper-shaped on rotors, tau_m 20 ms, laws' own gains, no anti-windup", {}),
    ("per-rotor clip instead of the SPEC 14.1 allocation", {"actuators": {"allocation": "clip"}}),
    ("rotor limits and lag off (ideal actuators)", {"actuators": {"mode": "ideal", "tau_m": None}}),
    ("motor lag off (tau_m = 0)", {"actuators": {"tau_m": 0.0}}),
    ("control rate 250 Hz (from 1 kHz)", {"simulation": {"control_every": 4}}),
    ("uncertainty off (0 %)", {"uncertainty": {"delta": 0.0}}),
    ("disturbances scaled to the rotors (paper-rotors)", {"disturbance": "paper-rotors"}),
    ("disturbances off", {"disturbance": {}}),
    ("gains auto (vehicle-scaled; anti-windup still off)", {"controller": {"gains": "auto"}}),
    ("outer loop 4x slower than inner (laws' own gains otherwise)", {"ratio": 4.0}),
    ("anti-windup on (laws' own gains)", {"anti_windup": True}),
)


def _ablated(change: dict):
    from quadsmc.scenario.files import load_scenario, scenario_from_dict

    base = load_scenario("paper-shaped").to_dict()
    base["include"] = []
    base["actuators"].update({"mode": "rotors", "tau_m": 0.02})
    base["controller"]["gains"] = "paper"
    for key, val in change.items():
        if key == "disturbance":
            base["disturbance"] = (load_scenario(val).to_dict()["disturbance"]
                                   if isinstance(val, str) else {"reading": "none"})
        elif key in ("ratio", "anti_windup"):
            continue
        else:
            base[key] = {**base[key], **val}
    return scenario_from_dict(base, source="ablation")


def _ablation_controller(sc, name: str, change: dict):
    """The controller of an ablation row: the laws' own gains (or ``auto``), anti-windup off
    unless the row switches it on, a slower outer loop when the row asks."""
    from quadsmc.controllers.gain_rule import auto_gains
    from quadsmc.controllers import make_controller

    dt_c = sc.simulation.control_dt
    tilt = float(np.deg2rad(sc.actuators.tilt_max_deg))
    kw = {"anti_windup": bool(change.get("anti_windup"))}
    if sc.gain_mode() == "auto":
        kw.update(auto_gains(name, sc.nominal_params(), dt_c, tilt, sc.controller.bandwidth))
    if "ratio" in change:
        # outer-loop gains set to 1/ratio of the paper's inner-loop 20 rad/s
        slow = 20.0 / change["ratio"]
        pos = {"nn-bftsmc": {"c": slow, "K": slow}, "nn-pd-smc": {"c": slow, "K": slow},
               "abftsmc": {"c": slow, "K": slow}, "pid-pos": {"omega": slow / 4}}
        if "+" in name:
            kw["position_gains"] = pos.get(name.partition("+")[0], {})
        elif name == "pid":
            kw["gains"] = {"position": pos["pid-pos"]}
        elif name == "se3":
            kw["gains"] = {"kx": [slow ** 2 / 16] * 2 + [16.0], "kv": [slow / 2] * 2 + [8.0]}
    if "+" in name or name == "pid":
        kw["cascade"] = {"tilt_max": tilt}
    return make_controller(name, sc.nominal_params(), dt_c, **kw)


def diagnosis(controllers=DIAGNOSED, rows=ABLATION, duration: float | None = None,
              progress=None) -> list[tuple[str, Cell]]:
    """The first ablation table, on our plant: ``(row, Cell)`` for every row and
    controller."""
    import importlib

    sim = importlib.import_module("quadsmc.simulation.loop")
    out = []
    for label, change in rows:
        sc = _shorten(_ablated(change), duration)
        for name in controllers:
            ctrl = _ablation_controller(sc, name, change)
            res = sim.simulate(sc, ctrl, log_signals=("att_ref", "tilt_limited"))
            cell = _cell(sc.name, name, "quadsmc", res)
            out.append((label, cell))
            if progress is not None:
                progress(cell)
    return out


def diagnosis_markdown(rows: list[tuple[str, Cell]], command: str) -> str:
    """The ablation as Markdown: rows factors, columns controllers; a cell is ``div t`` (the
    divergence time) or the position RMSE and the saturated share."""
    names = list(dict.fromkeys(c.controller for _, c in rows))
    labels = list(dict.fromkeys(r for r, _ in rows))
    table = {(r, c.controller): c for r, c in rows}
    lines = [f"Made by `{command}`. Cell: `div T` = diverged at T s; otherwise position RMSE (m) "
             "/ share of steps saturated.", "",
             "| factor switched | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for r in labels:
        cells = []
        for n in names:
            c = table[(r, n)]
            cells.append(f"div {c.diverged_at:.2f}" if c.diverged else
                         f"{c.pos_rmse:.3f} / {100 * c.saturated:.0f} %")
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: The crazyflie's failures (RISE, and PID on ``paper-rotors``), one factor at a time: RISE
#: with the rule's earlier mapping (α1 = ω, k_s + 1 = 2ω, α2 = ω/2) and each change.
CRAZYFLIE_ROWS = (
    ("RISE with the rule's earlier mapping (alpha1 = w, ks + 1 = 2w, alpha2 = w/2)", {}),
    ("motor lag off in the plant (tau_m = 0; gains unchanged)", {"actuators": {"tau_m": 0.0}}),
    ("rotor limits widened to [0, 10 omega_max] (lag kept; gains unchanged)",
     {"actuators": {"omega_min": 0.0, "omega_max": "10x"}}),
    ("sign term off (beta = 0)", {"attitude": {"beta": 0.0}}),
    ("anti-windup off", {"attitude": {"anti_windup": "off"}}),
    ("control step doubled (sign term integrated at half the rate)",
     {"simulation": {"control_every": "2x"}}),
    ("the rule's RISE mapping (alpha1 = alpha2 = w/3, ks + 1 = 9w/4)", {"mapping": "rule"}),
)
CRAZYFLIE_SCENARIOS = ("circle", "step-1m", "step-1m-prefiltered", "paper-rotors")


def _earlier_rise_mapping(sc) -> dict:
    """The auto rule's RISE gains before this diagnosis: α1 = ω, k_s + 1 = 2ω, α2 = ω/2."""
    from quadsmc.model.autogains import loop_bandwidths

    w = loop_bandwidths(sc.nominal_params(), sc.simulation.control_dt,
                        float(np.deg2rad(sc.actuators.tilt_max_deg)),
                        sc.controller.bandwidth).channels()
    return {"alpha1": w, "ks": [max(2 * x - 1, 0.1) for x in w], "alpha2": [x / 2 for x in w]}


def _crazyflie_case(scenario: str, change: dict):
    """``scenario`` on our plant with RotorPy's crazyflie (its parameters, limits and 72 ms
    lag as :func:`~quadsmc.plants.rotorpy.rotorpy_scenario` maps them; no wind), flown by
    ``nn-bftsmc+rise`` with ``auto`` gains and the row's ``change``."""
    from quadsmc.plants.rotorpy import rotorpy_scenario
    from quadsmc.scenario.files import load_scenario, scenario_from_dict

    base = rotorpy_scenario(load_scenario(scenario), "crazyflie")
    data = base.to_dict()
    data["include"] = []
    data["controller"] = {**data["controller"], "name": "nn-bftsmc+rise", "position": {},
                          "attitude": {} if change.get("mapping") == "rule"
                          else _earlier_rise_mapping(base)}
    for key, val in change.items():
        if key == "attitude":
            data["controller"]["attitude"] = {**data["controller"]["attitude"], **val}
        elif key in ("actuators", "simulation"):
            scale = {"10x": 10 * data["vehicle"]["omega_max"],
                     "2x": 2 * data["simulation"]["control_every"]}
            val = {k: scale.get(v, v) if isinstance(v, str) else v for k, v in val.items()}
            data[key] = {**data[key], **val}
    return scenario_from_dict(data, source=f"crazyflie diagnosis of {scenario}")


def crazyflie_diagnosis(rows=CRAZYFLIE_ROWS, scenarios=CRAZYFLIE_SCENARIOS,
                        pid_durations=(6.0, None), rotorpy_dt: float | None = 0.002,
                        progress=None):
    """The crazyflie's two undiagnosed failures (docs/actuators.md), one factor at a time.

    RISE: ``(row, Cell)`` per row of :data:`CRAZYFLIE_ROWS` and scenario, flown on our plant
    with the crazyflie's parameters (so lag, limits and gains can be switched one by one).
    PID on ``paper-rotors``: two RotorPy crazyflie flights, ``pid_durations`` (s; ``None``
    = the scenario's 20 s; the short one at RotorPy step ``rotorpy_dt``, as the earlier table
    was made), to compare the saturated share with the saturated time.

    Returns
    -------
    (list of (str, Cell), list of Cell)
    """
    import importlib

    sim = importlib.import_module("quadsmc.simulation.loop")
    rise = []
    for label, change in rows:
        for scn in scenarios:
            res = sim.simulate(_crazyflie_case(scn, change), log_signals=False)
            rise.append((label, _cell(scn, "nn-bftsmc+rise", "quadsmc (crazyflie)", res)))
            if progress is not None:
                progress(rise[-1][1])
    pid = []
    for d in pid_durations:
        pid.append(fly("paper-rotors", "pid", "crazyflie", d, rotorpy_dt if d else None))
        if progress is not None:
            progress(pid[-1])
    return rise, pid


def crazyflie_markdown(rise, pid, command: str) -> str:
    """The crazyflie diagnosis as Markdown: the RISE ablation (rows factors, columns
    scenarios) and the PID's two flights."""
    lines = [factor_markdown(
        rise, command, "RISE (under NN-BFTSMC, `auto` gains) on our plant with RotorPy's "
        "crazyflie parameters (72 ms lag, its rotor limits, no wind).",
        legend="position RMSE (m) / share of steps saturated.",
        cell=lambda c: f"{c.pos_rmse:.3f} / {100 * c.saturated:.1f} %")]
    lines += ["", "PID on `paper-rotors`, RotorPy crazyflie (`auto` gains):", "",
              "| flight | saturated % | saturated time s | last saturated step at s | verdict |",
              "|---|---|---|---|---|"]
    for c, bad in judge(pid):
        step = "" if c.rotorpy_dt is None else f" at a {1e3 * c.rotorpy_dt:g} ms RotorPy step"
        lines.append(f"| {c.flown:g} s{step} | "
                     f"{100 * c.saturated:.2f} | {c.saturated * c.flown:.2f} | "
                     f"{_fmt(c.last_saturated, '.2f')} | "
                     f"{'pass' if not bad else 'FAIL: ' + '; '.join(bad)} |")
    return "\n".join(lines)


#: ADRC on our plant (``adrc-pos+adrc``, the rule's gains, anti-windup on), one factor at a
#: time (the keys of :func:`one_factor`): the law as built (observer started at the nominal
#: total disturbance, actuator model, ``docs/baselines.md`` §14.4a–b), then each remedy taken
#: back, then the other elements.
_NO_LAG_MODEL = {"position": {"tau_act": 0.0}, "attitude": {"tau_act": 0.0}}
ADRC_ROWS = (
    ("ADRC as built (observer started at the nominal disturbance, actuator model)", {}),
    ("observer started at z = [y0, dy0, 0] (the earlier start: no gravity)",
     {"zero_start": True}),
    ("no actuator model in the observers (tau_act = 0, both halves)",
     {"controller": _NO_LAG_MODEL}),
    ("actuator model on the attitude half only (tau_act = 0 on x, y)",
     {"controller": {"position": {"tau_act": 0.0}}}),
    ("the earlier ADRC: both remedies taken back (two factors)",
     {"zero_start": True, "controller": _NO_LAG_MODEL}),
    ("motor lag off in the plant (tau_m = 0; controller unchanged)", {"actuators": {"tau_m": 0.0}}),
    ("anti-windup off (both halves)", {"controller": {"position": {"anti_windup": "off"},
                                                      "attitude": {"anti_windup": "off"}}}),
    ("position half PID (pid-pos+adrc)", {"name": "pid-pos+adrc"}),
    ("attitude half PID (adrc-pos+pid-att)", {"name": "adrc-pos+pid-att"}),
    ("observers at 2 w_c (from 4 w_c, both halves)", {"observer": 2.0}),
)
ADRC_SCENARIOS = ("step-1m", "step-1m-prefiltered", "paper-rotors", "circle")
#: ADRC on the crazyflie: RotorPy, then our plant with its parameters, and the rows of
#: :data:`ADRC_ROWS`.
ADRC_CRAZYFLIE_ROWS = (("on RotorPy's crazyflie (the acceptance cell)", {"rotorpy": True}),
                       ("our plant with the crazyflie's parameters, limits and lag", {}),
                       *ADRC_ROWS[1:])


def zero_start(ctrl, x0):
    """``ctrl`` (a cascade with ADRC halves) with every ADRC observer started as the law did
    before §14.4b (``docs/baselines.md``): z = [y0, ẏ0, 0] (and the actuator model's state at
    0), instead of the nominal total disturbance ``[y0, ẏ0, f0]`` (z3 = −g at hover)."""
    from quadsmc.controllers.adrc import ADRC, ADRCPosition

    x0 = np.asarray(x0, float)
    for half, (y, dy) in ((ctrl.attitude, (slice(2, 6), slice(8, 12))),
                          (ctrl.position, (slice(0, 2), slice(6, 8)))):
        if not isinstance(half, (ADRC, ADRCPosition)):
            continue

        def started_at_zero(batch, init=half.init, y=y, dy=dy):
            st = init(batch)
            st.eso[...] = 0.0
            st.eso[:, :, 0], st.eso[:, :, 1] = x0[y], x0[dy]
            st.started[:] = True
            return st

        half.init = started_at_zero
    return ctrl


def _lag_model(ctrl, tau_m: float, dt_c: float):
    """``ctrl`` whose ``applied`` input is passed through the nominal actuator model
    1/(τ_m s + 1) (exact ZOH step, started at the first applied input) before the law sees
    it: what INDI's input filter does (docs/controllers.md), tried on the other laws whose
    internal model takes the input."""
    applied = ctrl.applied
    k = 1.0 - math.exp(-dt_c / tau_m)
    held = {}

    def lagged(u_cmd, u_applied, state):
        u = np.asarray(u_applied, float)
        held["u"] = u.copy() if "u" not in held else held["u"] + k * (u - held["u"])
        applied(u_cmd, held["u"].copy(), state)

    ctrl.applied = lagged
    return ctrl


def one_factor(name: str, rows, scenarios, vehicle: str | None = None, progress=None,
               base: dict | None = None, duration: float | None = None):
    """``name`` (``auto`` gains, anti-windup on) on each scenario, one factor of ``rows``
    switched at a time: ``(row, Cell)`` per row and scenario.

    ``vehicle`` ``None`` flies our plant; a RotorPy vehicle flies our plant with that
    vehicle's parameters, limits and lag (:func:`~quadsmc.plants.rotorpy.rotorpy_scenario`,
    no wind), so that lag and limits can be switched. A row's change may hold ``name`` (another
    controller), ``controller`` (gain tables over the rule's), ``zero_start``
    (:func:`zero_start`), ``lag_model`` (:func:`_lag_model`), ``observer`` (ADRC's
    ω_o = ratio × ω_c on both halves), ``l1_at_loops`` (L1's filters at the rule's loop
    bandwidths), ``actuators`` or ``uncertainty`` (the plant only: the controller is built
    as without them) and ``rotorpy`` (fly RotorPy's ``vehicle`` itself). ``base`` holds gain tables under every row's own
    (``{"controller": {...}}``); ``duration`` shortens every flight.
    """
    import importlib

    from quadsmc.model.autogains import loop_bandwidths
    from quadsmc.plants.rotorpy import RotorPy, rotorpy_scenario
    from quadsmc.scenario.files import load_scenario, scenario_from_dict
    from quadsmc.simulation.loop import build_controller

    sim = importlib.import_module("quadsmc.simulation.loop")
    out = []
    for label, change in rows:
        for scn in scenarios:
            flown = _shorten(load_scenario(scn), duration)
            start = flown if vehicle is None else rotorpy_scenario(flown, vehicle)
            data = start.to_dict()
            data["include"] = []
            who = change.get("name", name)
            # the scenario's gain tables apply to the controller it names: name the one flown
            data["controller"] = {**data["controller"], "name": who, "gains": {},
                                  "position": {}, "attitude": {}}
            # the base's tables belong to ``name``, not to a controller a row swaps in
            tables = {} if "name" in change else dict((base or {}).get("controller", {}))
            for key, val in change.get("controller", {}).items():
                tables[key] = {**tables.get(key, {}), **val}
            data["controller"].update(tables)
            bw = loop_bandwidths(start.nominal_params(),
                                 start.simulation.control_dt,
                                 float(np.deg2rad(start.actuators.tilt_max_deg)),
                                 start.controller.bandwidth)
            if "observer" in change:   # ADRC: ω_o = ratio × ω_c on both halves
                k = change["observer"]
                data["controller"]["position"] = {"omega_o": k * bw.pos}
                data["controller"]["attitude"] = {"omega_o": [k * w for w in bw.channels()]}
            if change.get("l1_at_loops"):
                data["controller"]["gains"] = {**data["controller"].get("gains", {}),
                                               "omega_l1": [bw.pos] * 2 + list(bw.channels())}
            build = scenario_from_dict(data, source=f"diagnosis of {name} on {scn}")
            ctrl = build_controller(build, who)
            if change.get("zero_start"):
                ctrl = zero_start(ctrl, build.initial.state)
            if change.get("lag_model"):
                ctrl = _lag_model(ctrl, build.nominal_params().tau_m,
                                  build.simulation.control_dt)
            for key in ("actuators", "uncertainty"):
                if key in change:
                    data[key] = {**data[key], **change[key]}
            fly_sc = scenario_from_dict(data, source=f"diagnosis of {name} on {scn}")
            if change.get("rotorpy"):
                res = sim.simulate(flown, ctrl, log_signals=False, plant=RotorPy(vehicle))
            else:
                res = sim.simulate(fly_sc, ctrl, log_signals=False, plant="quadsmc")
            plant = (vehicle if change.get("rotorpy") else
                     "quadsmc" if vehicle is None else f"quadsmc ({vehicle})")
            out.append((label, _cell(scn, who, plant, res)))
            if progress is not None:
                progress(out[-1][1])
    return out


_OFF = 1e-6   # an L1 filter cut-off that lets no compensation through in 20 s, rad/s
#: l1-se3's failures on RotorPy before main's se3 fix (se3's ``feedforward = "feedback"``,
#: the R_d of the feedback differenced twice), one factor at a time: on RotorPy, then on our
#: plant with the vehicle's parameters (the keys of :func:`one_factor`).
L1_ROWS = (
    ("on RotorPy's hummingbird (the earlier acceptance cell: se3 feedforward = feedback)",
     {"rotorpy": True}),
    ("our plant with the hummingbird's parameters, limits and lag", {}),
    ("se3's feedforward from the reference (the fix, now the default)",
     {"controller": {"gains": {"feedforward": "reference"}}}),
    ("L1 off on every channel (se3)", {"name": "se3"}),
    ("L1 off on x, y, z (omega_l1 -> 0 there)",
     {"controller": {"gains": {"omega_l1": [_OFF] * 3 + [20.0] * 3}}}),
    ("L1 off on roll, pitch", {"controller": {"gains": {"omega_l1": [5.0, 5.0, 20.0, _OFF,
                                                                     _OFF, 20.0]}}}),
    ("L1 off on yaw", {"controller": {"gains": {"omega_l1": [5.0, 5.0, 20.0, 20.0, 20.0, _OFF]}}}),
    ("uncertainty off in the plant (gains unchanged)", {"uncertainty": {"delta": 0.0}}),
    ("motor lag off in the plant (gains unchanged)", {"actuators": {"tau_m": 0.0}}),
    ("anti-windup off", {"controller": {"gains": {"anti_windup": "off"}}}),
    ("predictor fed the applied input through the actuator model 1/(tau_m s + 1)",
     {"lag_model": True}),
    ("L1 filters at the loop bandwidths (omega_l1 = w_pos, w_pos, w_z, w_att, w_att, w_psi)",
     {"l1_at_loops": True}),
)


def l1_diagnosis(progress=None):
    """l1-se3's earlier failed cells taken apart (:data:`L1_ROWS`): the hummingbird's
    ``paper-rotors`` and ``circle``, the crazyflie's ``paper-rotors``, with se3's earlier
    feedforward (``"feedback"``) under every row that does not set it."""
    crazyflie = ((("on RotorPy's crazyflie (the earlier acceptance cell: se3 feedforward = "
                   "feedback)"), {"rotorpy": True}),
                 ("our plant with the crazyflie's parameters, limits and lag", {}), *L1_ROWS[2:])
    base = {"controller": {"gains": {"feedforward": "feedback"}}}
    return (one_factor("l1-se3", L1_ROWS, ("paper-rotors", "circle"), vehicle="hummingbird",
                       progress=progress, base=base),
            one_factor("l1-se3", crazyflie, ("paper-rotors",), vehicle="crazyflie",
                       progress=progress, base=base))


def adrc_diagnosis(progress=None):
    """ADRC's failed cells taken apart: on our plant (:data:`ADRC_ROWS`), and on the
    crazyflie's ``paper-rotors`` (:data:`ADRC_CRAZYFLIE_ROWS`)."""
    return (one_factor("adrc-pos+adrc", ADRC_ROWS, ADRC_SCENARIOS, progress=progress),
            one_factor("adrc-pos+adrc", ADRC_CRAZYFLIE_ROWS, ("step-1m", "paper-rotors"),
                       vehicle="crazyflie", progress=progress))


def _nn_fismc_mapping(bw, earlier: bool, sigma: float = 0.2) -> dict:
    """NN-FISMC's ``auto`` gains at bandwidths ``bw``: the rule's (:mod:`quadsmc.model.autogains`)
    or, ``earlier``, the mapping before this diagnosis (λ = η = ω, Λ = 0.1 ω^(2−σ))."""
    from quadsmc.controllers.nn_fismc import NNFISMC

    if not earlier:
        return NNFISMC.auto_rule(bw)
    w = bw.channels()
    return {"lam": w, "eta": w, "Lam": [0.1 * x ** (2 - sigma) for x in w]}


_LAM_OFF = 1e-6  # NN-FISMC needs Λ > 0: a weight that leaves the fractional integral no effect
#: The paper's pair on the crazyflie's steps: the scenarios of :func:`pair_diagnosis`.
PAIR_SCENARIOS = ("step-1m-prefiltered", "step-1m")


def pair_rows():
    """The rows of :func:`pair_diagnosis` and their base gain tables, ``(rows, base)``: NN-FISMC's
    earlier mapping (:func:`_nn_fismc_mapping`) under every row that does not set its own, at
    the crazyflie's bandwidths (:func:`~quadsmc.model.autogains.loop_bandwidths`)."""
    from quadsmc.model.autogains import loop_bandwidths
    from quadsmc.plants.rotorpy import rotorpy_scenario
    from quadsmc.scenario.files import load_scenario

    sc = rotorpy_scenario(load_scenario(PAIR_SCENARIOS[0]), "crazyflie")
    bw = loop_bandwidths(sc.nominal_params(), sc.simulation.control_dt,
                         float(np.deg2rad(sc.actuators.tilt_max_deg)), sc.controller.bandwidth)
    earlier, now = _nn_fismc_mapping(bw, True), _nn_fismc_mapping(bw, False)
    frozen = {"position": {"xi3": 0.0}, "attitude": {"xi1": 0.0, "xi2": 0.0, "Lam": _LAM_OFF}}
    rows = (
        (("on RotorPy's crazyflie (the acceptance cell; NN-FISMC's earlier mapping "
          "lam = eta = w, Lam = 0.1 w^(2-sigma))"), {"rotorpy": True}),
        ("our plant with the crazyflie's parameters, limits and lag", {}),
        ("motor lag off in the plant (tau_m = 0; gains unchanged)", {"actuators": {"tau_m": 0.0}}),
        ("position network frozen (xi3 = 0)", {"controller": {"position": {"xi3": 0.0}}}),
        ("attitude networks frozen (xi1 = xi2 = 0)",
         {"controller": {"attitude": {"xi1": 0.0, "xi2": 0.0}}}),
        ("fractional integral off (Lam = 1e-6)", {"controller": {"attitude": {"Lam": _LAM_OFF}}}),
        ("fractional integral off on z only (x would settle through the thrust)",
         {"controller": {"attitude": {"Lam": [_LAM_OFF, *earlier["Lam"][1:]]}}}),
        ("all three networks frozen and the fractional integral off (the linear loop)",
         {"controller": frozen}),
        ("position law ABFTSMC (abftsmc+nn-fismc)",
         {"name": "abftsmc+nn-fismc", "controller": {"attitude": earlier}}),
        ("position law NN-PD-SMC (nn-pd-smc+nn-fismc)",
         {"name": "nn-pd-smc+nn-fismc", "controller": {"attitude": earlier}}),
        ("attitude law FSMC (nn-bftsmc+fsmc, its rule)", {"name": "nn-bftsmc+fsmc"}),
        (("NN-FISMC's mapping now: (s + w)^2 (s + w/4), lam = 1.25 w, eta = w, "
          "Lam = w^(2-sigma)/4"), {"controller": {"attitude": now}}),
        ("the mapping now, position network frozen (xi3 = 0)",
         {"controller": {"attitude": now, "position": {"xi3": 0.0}}}),
        ("the mapping now, on RotorPy's crazyflie", {"controller": {"attitude": now},
                                                    "rotorpy": True}),
    )
    return rows, {"controller": {"attitude": earlier}}


def pair_diagnosis(scenarios=PAIR_SCENARIOS, progress=None):
    """The paper's pair on the crazyflie's prefiltered step (against the 3 s line), one
    factor at a time (:func:`one_factor`, vehicle ``crazyflie``, rows :func:`pair_rows`): on
    RotorPy and on our plant with the crazyflie's parameters, each integrating element
    switched off in turn (the three RBF networks, the fractional integral), the neighbours
    that settle, and NN-FISMC's mapping now.

    Returns
    -------
    list of (str, Cell)
    """
    rows, base = pair_rows()
    return one_factor(PAPER_PAIR, rows, scenarios, vehicle="crazyflie", progress=progress,
                      base=base)


def pair_markdown(rows, command: str) -> str:
    """:func:`pair_diagnosis` as Markdown (x's settling time, overshoot, end error, saturation)."""
    return factor_markdown(
        rows, command, f"`{PAPER_PAIR}` (`auto` gains, anti-windup on) on RotorPy's crazyflie, "
        "then on our plant with its parameters, limits and 72 ms lag (no wind).",
        legend=("x settling time (s, 2 % band) / overshoot (%) / x − x_ref at the end (m) / "
                "share of steps saturated."),
        cell=lambda c: (f"{_fmt(c.settling, '.2f')} / {c.overshoot:.2f} % / "
                        f"{c.x_final:+.3f} / {100 * c.saturated:.2f} %"))


def _flown(c: Cell) -> str:
    return (f"{c.pos_rmse:.3f} / {100 * c.saturated:.2f} % / "
            f"{_fmt(c.last_saturated, '.2f')}")


def factor_markdown(rows, command: str, what: str,
                    legend: str = ("position RMSE (m) / share of steps saturated / last "
                                   "saturated step at s."), cell=_flown) -> str:
    """A one-factor table as Markdown: rows factors, columns scenarios; a cell is ``div T``
    or ``cell(Cell)`` (default position RMSE / saturated share / start of the last saturated
    step), explained by ``legend``."""
    scns = list(dict.fromkeys(c.scenario for _, c in rows))
    labels = list(dict.fromkeys(r for r, _ in rows))
    table = {(r, c.scenario): c for r, c in rows}
    lines = [f"Made by `{command}`. {what} Cell: `div T` = diverged at T s; otherwise {legend}",
             "", "| factor switched | " + " | ".join(scns) + " |", "|---|" + "---|" * len(scns)]
    for r in labels:
        cells = [f"div {c.diverged_at:.2f}" if c.diverged else cell(c)
                 for c in (table[(r, s)] for s in scns)]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
