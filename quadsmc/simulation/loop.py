"""The discrete-time loop of SPEC §12: measure, control (zero-order hold), integrate by RK4.

For ``k = 0 … N−1`` at ``t_k = k·dt_c``: measure ``x_k`` (optional noise), the controller
computes ``u_k`` and advances its state by ``dt_c``; the plant integrates ``control_every``
steps of ``dt`` holding ``u_k``, disturbances evaluated at the stage times. Each batch member
is checked for divergence (SPEC §11) after every plant step; a diverged member is frozen at
its last state and flagged with the time, the others go on.
"""

from __future__ import annotations

import enum
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from quadsmc.controllers.base import Track, VehicleController
from quadsmc.controllers.compiled import compile_errors, compiled_form, slice_record
from quadsmc.controllers.registry import make_controller, vehicle_gain_names
from quadsmc.scenario.disturbances import Disturbance, DisturbanceSet
from quadsmc.model.faults import DelayLine, Faults
from quadsmc.integrity import check_interrupt
from quadsmc.simulation.checks import check_simulate
from quadsmc.limits import check_simulation
from quadsmc.model.plant import Plant
from quadsmc.plants.base import PlantDescription
from quadsmc.plants.choice import describe
from quadsmc.simulation.compiled import (compiled_enabled, divergence_code, member_slices,
                                         run_chunk, threads_for)
from quadsmc.simulation.results import METRIC_SIGNALS, SimResult, run_metadata
from quadsmc.scenario.files import Scenario
from quadsmc.model.truth import TRUTH_CHANNELS, TRUTH_SIGNALS, TruthLog
from quadsmc.model.vehicles import QuadParams

__all__ = ["simulate", "simulate_scenarios", "build_controller", "Divergence"]


class Divergence(enum.IntEnum):
    """Why a batch member was stopped (SPEC §11)."""

    NONE = 0
    NONFINITE = 1
    TILT = 2
    POSITION = 3

    @property
    def message(self) -> str:
        return {0: "ran to the end", 1: "non-finite state or input",
                2: "|roll| or |pitch| beyond pi/2",
                3: "position error beyond the divergence bound"}[int(self)]


def build_controller(scenario: Scenario, name: str | None = None) -> VehicleController:
    """The scenario's controller (or ``name`` with the scenario's gains), on nominal parameters.

    The tilt limit of ``[actuators]`` goes into the cascade settings; in ``rotors`` mode every
    law's anti-windup (SPEC §14.2) is on unless its gains say otherwise. The gains start from
    the scenario's base (:meth:`Scenario.gain_mode`: the vehicle-scaled rule of
    :mod:`quadsmc.model.autogains`, or the laws' defaults) with the scenario's tables over it, and the
    ``tilt_max`` gain of a whole-vehicle controller that has one (se3) comes from it too unless
    its gains set it.
    """
    c = scenario.controller
    dt_c = scenario.simulation.control_dt
    tilt = float(np.deg2rad(scenario.actuators.tilt_max_deg))
    cascade = {"tilt_max": tilt, **c.cascade}
    chosen = name or c.name
    same = chosen == c.name
    explicit = dict(gains=c.gains if same and isinstance(c.gains, dict) else None,
                    position_gains=c.position if same else None,
                    attitude_gains=c.attitude if same else None)
    if scenario.gain_mode() == "auto":
        from quadsmc.controllers.gain_rule import auto_gains
        base = auto_gains(chosen, scenario.nominal_params(), dt_c, tilt, c.bandwidth)
        kwargs = {k: _merge_gains(base.get(k), v) for k, v in explicit.items()}
    else:
        kwargs = explicit
    if "+" in chosen or chosen == "pid":
        kwargs["cascade"] = cascade
    else:
        if cascade.get("position_every", 1) != 1:
            raise ValueError(f"controller = {chosen!r}: controller.cascade.position_every = "
                             f"{cascade['position_every']} needs a POSITION+ATTITUDE pairing (or pid); "
                             "a whole-vehicle controller has no position half to run slower")
        if "tilt_max" in vehicle_gain_names(chosen) and "tilt_max" not in (kwargs["gains"] or {}):
            kwargs["gains"] = {**(kwargs["gains"] or {}), "tilt_max": tilt}
    return make_controller(chosen, scenario.nominal_params(), dt_c,
                           anti_windup=scenario.actuators.mode == "rotors", **kwargs)


def _merge_gains(base, top):
    """``top`` over ``base``, nested tables merged (a PID's position/attitude parts)."""
    if not base:
        return top
    out = dict(base)
    for k, v in (top or {}).items():
        out[k] = _merge_gains(out.get(k), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


@njit(cache=True, nogil=True)
def _divergence_codes(x, u, pos_ref, bound, code):
    """Fill ``code`` (B,) with the SPEC §11 divergence code of each member; True if any."""
    found = False
    for b in range(x.shape[0]):
        c = divergence_code(x, b, u, pos_ref, b if pos_ref.shape[0] > 1 else 0, bound)
        code[b] = c
        found = found or c > 0
    return found


def _divergence(x, u, pos_ref, bound):
    """Divergence code per member (SPEC §11), shape ``(B,)``; ``None`` when no member diverged."""
    code = np.empty(x.shape[0], dtype=np.int8)
    pos_ref = np.ascontiguousarray(np.atleast_2d(pos_ref), dtype=float)
    return code if _divergence_codes(x, u, pos_ref, float(bound), code) else None


def _signal_bytes(wanted, *groups) -> int:
    """Bytes one member's logged signals take per step."""
    return sum(np.asarray(v)[0].nbytes if np.ndim(v) else np.asarray(v).nbytes
               for g in groups for name, v in g.items() if wanted is None or name in wanted)


def _signal_logs(form, plant, N, batch, log_signals, wanted):
    """Logs of the compiled loop: ``(bytes per member-step, signals, flog, blog, fcols,
    bcols, plant_f, plant_b)``; ``signals`` are views of ``flog``/``blog`` (B, N, …) in the
    order the Python loop logs them (unset: the caller fills what a stop leaves unwritten)."""
    entries = list(form.signals)
    plant_f, plant_b = form.n_float, form.n_bool
    fc, bc = plant_f, plant_b
    for name, is_bool, width in plant.compiled_signals:
        entries.append((name, is_bool, bc if is_bool else fc, width))
        if is_bool:
            bc += max(width, 1)
        else:
            fc += max(width, 1)
    chosen = [e for e in entries if log_signals and (wanted is None or e[0] in wanted)]
    fcols, bcols, where = [], [], []
    for name, is_bool, col, width in chosen:
        cols = bcols if is_bool else fcols
        where.append((name, is_bool, len(cols), width))
        cols.extend(range(col, col + max(width, 1)))
    flog = np.empty((batch, N, len(fcols)))
    blog = np.empty((batch, N, len(bcols)), bool)
    signals = {name: (blog if is_bool else flog)[:, :, j:j + width] if width
               else (blog if is_bool else flog)[:, :, j]
               for name, is_bool, j, width in where}
    nbytes = sum(max(w, 1) * (1 if b else 8) for _, b, _, w in chosen)
    return (nbytes, signals, flog, blog, np.array(fcols, np.int64), np.array(bcols, np.int64),
            plant_f, plant_b)


def _rows(a, lo, hi, batch):
    """Rows ``lo … hi − 1`` of a per-member array (``batch`` rows), else ``a`` (shared)."""
    return a[lo:hi] if batch > 1 and a.ndim and a.shape[0] == batch else a


def _run_compiled(name, form, plant, plan, x, X, U, Ucmd, infeasible, saturated, code,
                  diverged_at, frozen, t, ref, rng, noise_std, logs, truth, packed, progress,
                  every, threads):
    """The control loop in chunks of :func:`quadsmc.simulation.compiled.run_chunk`, at most a
    disturbance block long and ending where the Python loop reports progress, the batch split
    into ``threads`` contiguous slices of members flown in parallel (the loop releases the
    GIL; members are independent, so the bits do not depend on the split). Arrays are
    member-major. Returns the number of control steps flown (less than N when every member
    diverged)."""
    N, n_sub, batch = Ucmd.shape[1], plan.control_every, x.shape[0]
    tau = plan.delay
    r3 = [np.ascontiguousarray(a.reshape(N + 1, -1, 4).transpose(1, 0, 2), dtype=float)
          for a in ref]
    _, _, flog, blog, fcols, bcols, plant_f, plant_b = logs
    has_truth = truth is not None
    if has_truth:
        tlog = tuple(truth.values())
        P0 = np.ascontiguousarray(np.atleast_2d(packed)[:1], dtype=float)
    else:
        tlog, P0 = (np.zeros((batch, 0, 1)),) * 5, np.zeros((1, 13))
    kernel = plant.compiled()
    n_pf = sum(max(w, 1) for _, b, w in plant.compiled_signals if not b)
    n_pb = sum(max(w, 1) for _, b, w in plant.compiled_signals if b)
    plant_sig = bool(np.any(fcols >= plant_f) or np.any(bcols >= plant_b))
    std = np.ascontiguousarray(noise_std, dtype=float)
    bound = plan.divergence_bound
    slices = member_slices(batch, min(threads, batch))
    # Per member, shared by the parts that fly it over the run: the delay line, the signals'
    # step values (a law may write one only at its own rate).
    dbuf = np.repeat(np.asarray(x, float)[:, None], tau + 1, axis=1)  # as DelayLine
    fs = np.full((batch, form.n_float + n_pf), np.nan)
    bs = np.zeros((batch, form.n_bool + n_pb), bool)

    def part(lo, hi, xs, delay_i, alone):
        rw = lambda a: _rows(a, lo, hi, batch)  # noqa: E731
        return dict(
            lo=lo, hi=hi, x=xs, first=-1, stopped=False, types={},
            gains=slice_record(form.gains, lo, hi, batch, state=False),
            state=slice_record(form.state, lo, hi, batch, state=True),
            plant=slice_record(kernel, lo, hi, batch, state=False),
            logs=(X[lo:hi], U[lo:hi], Ucmd[lo:hi], infeasible[lo:hi], saturated[lo:hi],
                  code[lo:hi], diverged_at[lo:hi], frozen[lo:hi], *(rw(a) for a in r3), bound),
            delay=(dbuf[lo:hi], delay_i),
            sig=(fs[lo:hi], bs[lo:hi], fcols, bcols, flog[lo:hi], blog[lo:hi], plant_f, plant_b,
                 plant_sig, tuple(a[lo:hi] for a in tlog), has_truth, P0, alone))

    parts = [part(lo, hi, x[lo:hi], np.zeros(1, np.int64), len(slices) == 1)
             for lo, hi in slices]
    firsts = []  # the step at whose end each part flown to its end had every member frozen
    span = max(1, plant.block // n_sub)

    def fly(part, k, end, noise, d):
        if part["stopped"]:
            return end
        lo, hi = part["lo"], part["hi"]
        dp = np.ascontiguousarray(d[..., lo:hi, :]) if hi - lo < batch and d.shape[-2] == batch \
            else d
        args = (k, end, n_sub, plant.dt, t, part["plant"], dp, part["x"], *part["logs"],
                noise[lo:hi], std, *part["delay"], *part["sig"])
        kn, part["x"], part["stopped"], first = run_chunk(form, part["gains"], part["state"],
                                                          *args, memo=part["types"])
        if part["first"] < 0:
            part["first"] = first
        return kn

    def flying(parts, k):
        """The parts that fly on from step ``k``: a diverged member is dropped (its state
        held in ``X``, its later logs blanked by :func:`_blank_after_divergence`), so it
        costs a batch nothing after the chunk it diverged in."""
        out = []
        for p in parts:
            lo, hi = p["lo"], p["hi"]
            gone = frozen[lo:hi]
            if not gone.any():
                out.append(p)
                continue
            if gone.all():
                firsts.append(p["first"])
            X[lo:hi][gone, k + 1:] = X[lo:hi][gone, k:k + 1]
            edges = np.flatnonzero(np.diff(np.concatenate([[True], gone, [True]]).astype(np.int8)))
            for a, b in zip(edges[::2], edges[1::2]):  # runs of members still flying
                out.append(part(lo + a, lo + b, p["x"][a:b], p["delay"][1].copy(), False))
        return out

    pool = ThreadPoolExecutor(len(parts)) if len(parts) > 1 else None
    try:
        k = 0
        while k < N:
            end = min(N, k + span, (k + every - 1) // every * every + 1)
            # one draw per control step, as the Python loop makes (``rng`` may be any object
            # with its ``standard_normal``, e.g. a campaign's per-run streams)
            noise = np.zeros((batch, 0, 12)) if rng is None else np.stack(
                [rng.standard_normal((batch, 12)) for _ in range(end - k)], axis=1)
            d = plant.disturbance_steps(k * n_sub, (end - k) * n_sub)
            with compile_errors(name):  # the first chunk compiles, before any step is flown
                if pool is None:
                    k = max(fly(p, k, end, noise, d) for p in parts)
                else:
                    k = max(pool.map(lambda p, k=k, e=end: fly(p, k, e, noise, d), parts))
            check_interrupt()  # Ctrl-C stops the run here, between chunks (quadsmc.integrity)
            if progress is not None and (k - 1) % every == 0:
                progress(k - 1, N)
            if parts[0]["stopped"]:
                return k
            parts = flying(parts, k)
            if not parts:
                done = max(firsts) + 1
                X[:, done + 1:] = X[:, done:done + 1]
                infeasible[:, done:] = False
                saturated[:, done:] = False
                return done
    finally:
        if pool is not None:
            pool.shutdown()
    return N


def preview_reference(scenario, ctrl, t, ref, own: bool):
    """The grid and track :meth:`~VehicleController.set_reference` hands a law that previews
    (SPEC §15.4): the scenario's own reference sampled its :attr:`preview_horizon` past the
    run's end (a reference given as arrays ends with the run: the law holds its last
    sample)."""
    ahead = ctrl.preview_horizon
    if not (own and ahead > 0):
        return t, ref
    dt_c = t[1] - t[0]
    longer = np.arange(len(t) + int(np.ceil(ahead / dt_c - 1e-9))) * dt_c  # as plan.times()
    model = scenario.reference_model()
    return longer, model.sample(longer, start=np.asarray(scenario.initial.state)[[0, 1, 2, 5]])


def _blank_after_divergence(frozen, diverged_at, t, n_sub, member_major, logs, flags):
    """A diverged member's logs after its divergence as if it had flown alone (the loop stops
    when every member has diverged): inputs and float signals NaN, bool signals True, the
    infeasible and saturated flags False from the step after the one it diverged in. So a
    run's numbers never depend on the members it shared a batch with."""
    dt_c = t[1] - t[0]
    for b in np.flatnonzero(frozen):
        # diverged_at = t_k + j·dt with 1 ≤ j ≤ n_sub: in (t_k, t_k+1]
        d = int(np.floor((diverged_at[b] - t[0]) / dt_c - 0.5 / n_sub)) + 1
        for a in logs:
            (a[b, d:] if member_major else a[d:, b])[...] = True if a.dtype == bool else np.nan
        for a in flags:
            (a[b, d:] if member_major else a[d:, b])[...] = False


def simulate(scenario: Scenario, controller: VehicleController | str | None = None, *,
             batch: int = 1, params: QuadParams | None = None,
             disturbance: Disturbance | None = None, x0=None, reference: Track | None = None,
             reference_written=None, rng: np.random.Generator | None = None, progress=None,
             log_signals: bool | tuple[str, ...] | None = None,
             plant: Plant | PlantDescription | str | None = None,
             faults: Faults | None = None, threads: int | None = None) -> SimResult:
    """Simulate a scenario for a batch of vehicles.

    Parameters
    ----------
    scenario : Scenario
        Grid, vehicle, actuators, references, disturbances, sensors and default controller.
    controller : VehicleController or str, optional
        A controller instance, a registered name, or ``None`` for the scenario's own.
    batch : int
        Number of vehicles ``B``.
    params : QuadParams, optional
        True plant parameters (floats or ``(B,)`` arrays); default: the scenario's
        uncertainty applied to its nominal vehicle.
    disturbance : Disturbance, optional
        Overrides the scenario's (e.g. with per-member amplitude and phase draws).
    x0 : array_like, shape (12,) or (B, 12), optional
        Initial states; default the scenario's.
    reference : Track, optional
        Sampled references on the control grid, arrays ``(N+1, 4)`` or per member
        ``(N+1, B, 4)``; default the scenario's (prefiltered where it says so).
    reference_written : array_like, optional
        The references as written (before any prefilter), shape of ``reference.r``; what the
        default metrics are taken against. Default: ``reference.r``, or the scenario's.
    rng : numpy.random.Generator, optional
        Source of uncertainty draws and sensor noise; default seeded from the scenario.
    progress : callable, optional
        ``progress(k, n)`` (control steps done, of ``n``) called every simulated second and
        at the end.
    log_signals : bool or tuple of str
        Log the controller's internal signals: all (True), none (False), only those named,
        or (default, ``None``) what :meth:`SimResult.metrics` and the figures read:
        :data:`~quadsmc.simulation.results.METRIC_SIGNALS` plus the estimates the controller declares
        (:meth:`~quadsmc.controllers.base.VehicleController.estimates`) and their truths, which
        bounds memory for large batches; ``True`` keeps every signal (S, F̂, ĝ, …; SPEC §12).
        With the signals come the estimator truths of SPEC §14.3 (``truth.F``, ``truth.g``,
        ``truth.D``, ``truth.adrc``, ``truth.adrc_xy``, :mod:`quadsmc.model.truth`; NaN on a plant
        that is not the SPEC §2 model), logged when ``True`` or when the set names one of them.
    plant : str, PlantDescription or Plant, optional
        What to fly (:func:`quadsmc.plants.choice.describe`): ``"quadsmc"``, the SPEC §2 model
        (:class:`~quadsmc.plants.base.OurModel`) with the scenario's actuators, ``params``,
        ``disturbance`` and ``faults``; ``"hummingbird"`` or ``"crazyflie"``, RotorPy's
        vehicle (:class:`~quadsmc.plants.rotorpy.RotorPy`, the scenario's ``[rotorpy]`` wind
        and engine; the scenario is flown as :func:`~quadsmc.plants.rotorpy.rotorpy_scenario`
        makes it); a description; or a plant built by hand. Default: the scenario's choice,
        RotorPy's ``[rotorpy] vehicle`` when ``[rotorpy] fly`` is set, else ours.
    faults : Faults, optional
        Overrides the scenario's ``[faults]`` (SPEC §14.6; member b's random directions are
        drawn from ``SeedSequence([seed, b, FAULT_STREAM])``).
    threads : int, optional
        Threads the compiled loop splits the batch over (members are independent, so the
        results are the same bits for any number); default
        :func:`~quadsmc.simulation.compiled.default_threads` (``QUADSMC_THREADS``, else every
        core the process may use, 1 inside a Dask worker).

    Notes
    -----
    The controller at ``t_k`` sees the state of ``t_k − τ`` (``[sensors] delay``, whole plant
    steps, :class:`~quadsmc.model.faults.DelayLine`) plus the sensor noise (SPEC §14.6).

    Returns
    -------
    SimResult

    Raises
    ------
    quadsmc.arguments.ArgumentError
        An argument it cannot use (:func:`quadsmc.simulation.checks.check_simulate`).
    quadsmc.limits.ResourceLimitError
        Before anything is allocated, when the run's logs (steps × batch × signals) exceed
        the memory budget (:func:`quadsmc.limits.memory_budget`).

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> sc = load_scenario("hover")
    >>> res = simulate(sc.model_copy(update={"simulation": sc.simulation.model_copy(
    ...     update={"duration": 0.1})}))
    >>> res.x.shape
    (1, 101, 12)
    """
    check_simulate(scenario, controller, batch=batch, params=params, disturbance=disturbance,
                   x0=x0, reference=reference, reference_written=reference_written, rng=rng,
                   progress=progress, log_signals=log_signals, plant=plant, faults=faults)
    flown = describe(plant, scenario)
    scenario = flown.scenario(scenario)
    plan = scenario.plan()  # the scenario resolved once: rates, steps, grid, delays
    dt, n_sub, dt_c, N = plan.dt, plan.control_every, plan.control_dt, plan.steps
    per_member_ref = reference is not None and np.ndim(reference[0]) == 3
    check_simulation(N, batch, per_member_reference=per_member_ref)
    if rng is None:
        rng = np.random.default_rng(plan.seed)
    if params is None:
        params = scenario.true_params(batch, rng)
    if isinstance(controller, VehicleController):
        ctrl = controller
        if abs(ctrl.dt - dt_c) > 1e-12:
            raise ValueError(f"controller dt = {ctrl.dt}: expected the scenario's control step {dt_c}")
    else:
        ctrl = build_controller(scenario, controller)
    if faults is None:
        faults = scenario.faults.faults(ctrl.params, [(plan.seed, b) for b in range(batch)])
    plant = flown.build(scenario, params, batch=batch, disturbance=disturbance, faults=faults)
    noise_std = np.asarray(scenario.sensors.noise_std)
    noisy = bool(np.any(noise_std > 0))

    x = np.empty((batch, 12))
    x[:] = scenario.initial.state if x0 is None else np.asarray(x0, dtype=float)
    t = plan.times()
    if reference is None:
        model = scenario.reference_model()
        ref = model.sample(t, start=np.asarray(scenario.initial.state)[[0, 1, 2, 5]])
        written = model.written(t).r
    else:
        ref = Track(*(np.asarray(a, dtype=float) for a in reference))
        if ref.r.shape[0] != N + 1 or ref.r.shape[-1] != 4 or ref.r.ndim not in (2, 3):
            raise ValueError(f"reference: shape {ref.r.shape}; expected ({N + 1}, 4) or ({N + 1}, B, 4)")
        written = ref.r
    if reference_written is not None:
        written = np.asarray(reference_written, dtype=float)
        if written.shape != ref.r.shape:
            raise ValueError(f"reference_written: shape {written.shape}; expected {ref.r.shape}"
                             " (that of the reference)")

    plant.start(x)
    ctrl.set_reference(*preview_reference(scenario, ctrl, t, ref, reference is None))
    form = None
    if compiled_enabled() and plant.compiled() is not None:
        form = compiled_form(ctrl, batch)
    # The Python loop logs time-major, so each step writes one contiguous block; the compiled
    # loop member-major, so each thread's members are one block. Results are batch-major.
    # The compiled loop writes every row it reaches and fills the rest after a stop, so its
    # logs need no first fill (one memory pass fewer).
    if form is None:
        shape, unset = (lambda n, *rest: (n, batch, *rest)), (lambda s: np.full(s, np.nan))
    else:
        shape, unset = (lambda n, *rest: (batch, n, *rest)), np.empty
    X = np.empty(shape(N + 1, 12))
    U = unset(shape(N, 4))
    Ucmd = unset(shape(N, 4))
    infeasible = np.zeros(shape(N), bool)
    saturated = np.zeros(shape(N), bool)
    signals: dict[str, np.ndarray] = {}
    code = np.zeros(batch, dtype=np.int8)
    diverged_at = np.full(batch, np.nan)
    frozen = np.zeros(batch, bool)
    any_frozen = False
    if log_signals is None:  # what the metrics and figures read
        declared = dict(ctrl.estimates())
        log_signals = (*METRIC_SIGNALS, *declared, *declared.values())
    wanted = None if isinstance(log_signals, bool) else frozenset(log_signals)
    # The estimator truth of SPEC §14.3, logged with the signals when they are wanted.
    truth = None
    truth_bytes = 0
    if log_signals is True or (wanted is not None and not wanted.isdisjoint(TRUTH_SIGNALS)):
        truth_bytes = TruthLog.STEP_BYTES
        check_simulation(N, batch, per_member_reference=per_member_ref, signal_bytes=truth_bytes)
        if form is None:
            truth = TruthLog(N, batch, ctrl.params.packed)
        else:
            truth = {k: np.empty(shape(N, len(c))) for k, c in TRUTH_CHANNELS.items()}

    def log(k, sig):
        for name, val in sig.items():
            if wanted is not None and name not in wanted:
                continue
            arr = signals.get(name)
            if arr is None:
                val = np.asarray(val)
                arr = signals[name] = np.full((N, batch) + val.shape[1:], np.nan,
                                              dtype=float if val.dtype != bool else bool)
            arr[k] = val

    every = plan.progress_every
    status, message = "finished", "ran to the end"
    if form is None:
        X[0] = x
    else:
        X[:, 0] = x
        logs = _signal_logs(form, plant, N, batch, log_signals, wanted)
        if log_signals:
            check_simulation(N, batch, per_member_reference=per_member_ref,
                             signal_bytes=truth_bytes + logs[0])
        done = _run_compiled(ctrl.name, form, plant, plan, x, X, U, Ucmd, infeasible,
                             saturated, code, diverged_at, frozen, t, ref,
                             rng if noisy else None, noise_std, logs, truth, ctrl.params.packed,
                             progress, every, threads_for(batch, threads))
        signals.update(logs[1])
        if done < N:
            status, message = "failed", "every member diverged"
            for a in (U, Ucmd, logs[2], *(truth.values() if truth else ())):
                a[:, done:] = np.nan
            logs[3][:, done:] = True  # as np.full(…, nan, bool) in the Python loop
    cstate = ctrl.init(batch) if form is None else None
    delay = DelayLine(plan.delay, x) if plan.delay else None
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(N) if form is None else ():
            tk = t[k]
            xd = x if delay is None else delay.read()
            xm = xd + rng.standard_normal(x.shape) * noise_std if noisy else xd
            r_k = (Track(ref.r[k], ref.dr[k], ref.ddr[k]) if per_member_ref
                   else Track(ref.r[k][None], ref.dr[k][None], ref.ddr[k][None]))
            u_cmd, cstate = ctrl.step(tk, xm, r_k, cstate)
            Ucmd[k] = u_cmd
            for j in range(n_sub):
                x_new, u_app, inf, sat = plant.step(tk + j * dt, k * n_sub + j, x, u_cmd, ~frozen)
                if truth is not None and j == 0:
                    truth.record(k, x, u_app, plant.truth_inputs())
                infeasible[k] |= inf
                saturated[k] |= sat
                new_code = _divergence(x_new, u_app, ref.r[min(k + 1, N), ..., :3],
                                       plan.divergence_bound)
                newly = None if new_code is None else (new_code > 0) & ~frozen
                if newly is not None and newly.any():
                    code[newly] = new_code[newly]
                    diverged_at[newly] = tk + (j + 1) * dt
                    frozen |= newly
                    any_frozen = True
                if any_frozen:
                    x_new[frozen] = x[frozen]
                x = x_new
                if delay is not None:
                    delay.push(x)
            # SPEC §14.2: the controller learns what the rotor limits let through.
            ctrl.applied(u_cmd, u_cmd if plant.u_allocated is None else plant.u_allocated,
                         cstate)
            U[k] = u_app
            X[k + 1] = x
            if log_signals:
                if k == 0:  # the signals' sizes are known now, before their logs exist
                    check_simulation(N, batch, per_member_reference=per_member_ref,
                                     signal_bytes=truth_bytes + _signal_bytes(
                                         wanted, cstate.signals, plant.signals))
                log(k, cstate.signals)
                log(k, plant.signals)
            check_interrupt()  # Ctrl-C stops the run here, between steps (quadsmc.integrity)
            if progress is not None and k % every == 0:
                progress(k, N)
            if frozen.all():
                status, message = "failed", "every member diverged"
                X[k + 2:] = X[k + 1]
                break
    ctrl.set_reference(None, None)  # the run's reference is the run's only
    if progress is not None:
        progress(N, N)
    if truth is not None:
        tsig = truth.signals if form is None else truth
        signals.update({k: v for k, v in tsig.items() if wanted is None or k in wanted})
    if any_frozen or frozen.any():
        _blank_after_divergence(frozen, diverged_at, t, n_sub, form is not None,
                                (U, Ucmd, *signals.values()), (infeasible, saturated))
    if frozen.any() and status != "failed":
        status, message = "partial", f"{int(frozen.sum())} of {batch} members diverged"
    reasons = [Divergence(c).message for c in code]
    meta = run_metadata(scenario, ctrl, params, seed=plan.seed, batch=batch)
    meta["plant"] = plant.metadata()
    meta["estimates"] = dict(ctrl.estimates())
    bm = (lambda a: np.moveaxis(a, 0, 1)) if form is None else (lambda a: a)  # noqa: E731
    return SimResult(t=t, x=bm(X), u=bm(U), u_cmd=bm(Ucmd), ref=ref, ref_written=written,
                     signals={k: bm(v) for k, v in signals.items()},
                     infeasible=bm(infeasible), saturated=bm(saturated),
                     diverged=frozen.copy(), diverged_at=diverged_at, diverged_reason=reasons,
                     status=status, message=message, controller=ctrl.name, meta=meta)


def simulate_scenarios(scenarios, controller: str | None = None, **kwargs) -> list[SimResult]:
    """Run several scenarios that share a time grid and vehicle as one batch, one member each.

    The members differ in references, disturbances, initial states and uncertainty; the
    controller is built once from the first scenario's nominal vehicle and the given name (or
    its own). Returns one single-member :class:`SimResult` per scenario, as if each had been
    simulated alone (batch members are independent).

    Parameters
    ----------
    scenarios : sequence of Scenario
        Same ``[simulation]`` (but the seed), ``[vehicle]``, ``[actuators]`` and ``[sensors]``.
    controller : str, optional
        Controller name; default the first scenario's.
    **kwargs
        Passed to :func:`simulate` (``progress``, ``log_signals``, …).

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> a = load_scenario("hover")
    >>> a = a.model_copy(update={"simulation": a.simulation.model_copy(update={"duration": 0.01})})
    >>> b = a.model_copy(update={"name": "b", "reference": a.reference.model_copy(update={"x": "1"})})
    >>> [r.meta["scenario"]["name"] for r in simulate_scenarios([a, b])]
    ['hover', 'b']

    Raises
    ------
    ValueError
        If the scenarios' grids, nominal vehicles or actuators differ.
    """
    from quadsmc.model.vehicles import UNCERTAIN_FIELDS, apply_uncertainty

    first = scenarios[0]
    for sc in scenarios[1:]:
        for part in ("simulation", "vehicle", "actuators", "sensors"):
            a, b = getattr(first, part), getattr(sc, part)
            if part == "simulation":
                a, b = a.model_copy(update={"seed": 0}), b.model_copy(update={"seed": 0})
            if a != b:
                raise ValueError(f"scenario {sc.name!r}: [{part}] differs from {first.name!r}; "
                                 "expected the same for every scenario of one batch")
    t = first.plan().times()
    models = [sc.reference_model() for sc in scenarios]
    tracks = [m.sample(t, start=np.asarray(sc.initial.state)[[0, 1, 2, 5]])
              for m, sc in zip(models, scenarios)]
    ref = Track(*(np.stack([tr[i] for tr in tracks], axis=1) for i in range(3)))
    written = np.stack([m.written(t).r for m in models], axis=1)
    nominal = first.nominal_params()
    members = [sc.true_params(1, np.random.default_rng(sc.simulation.seed)) for sc in scenarios]
    factors = {k: np.array([float(np.asarray(getattr(p, k)).ravel()[0]) / getattr(nominal, k)
                            if getattr(nominal, k) else 1.0 for p in members])
               for k in UNCERTAIN_FIELDS}
    params = apply_uncertainty(nominal, factors)
    dist = DisturbanceSet(tuple(sc.disturbance.disturbance() for sc in scenarios))
    x0 = np.array([sc.initial.state for sc in scenarios])
    res = simulate(first, controller, batch=len(scenarios), params=params, disturbance=dist,
                   x0=x0, reference=ref, reference_written=written, **kwargs)
    return [res.member(i, meta_scenario=sc) for i, sc in enumerate(scenarios)]
