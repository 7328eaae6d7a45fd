"""The batch of vehicles both environments fly: B members, each in its own episode.

:class:`Batch` holds every member's state, plant rows, delay line, noise and disturbance
buffers and (residual mode) the controller's records, steps them all in one compiled call
(:func:`quadsmc.envs.kernels.env_step`, then :func:`~quadsmc.envs.kernels.finish_rows`, on
each thread's slice of the members) and resets members one by one to a run of the task's
campaign (:func:`quadsmc.envs.task.members`), set up at the reset or ahead of it, many runs
together (:meth:`Batch.prefetch`; the same bits). The single environment is a batch of one;
the vector environment a batch of ``num_envs``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import typed

from quadsmc.controllers.compiled import (CompiledLaw, compile_errors, compiled_form,
                                          records_of, slice_record)
from quadsmc.envs.kernels import (RATES, RESIDUAL, env_step, finish_rows, measure, no_step,
                                  observe_rows, start_member)
from quadsmc.envs.reward import RewardWeights
from quadsmc.envs.spaces import (OBS_BASE, RATE_GAIN, RATE_MAX, RESIDUAL_SCALE, input_scale,
                                 mode_code)
from quadsmc.envs.task import EnvSetupError, members
from quadsmc.scenario.disturbances import Disturbance
from quadsmc.simulation.compiled import member_slices, threads_for

__all__ = ["Batch"]

#: Sensor-noise rows a member draws at a time (as a campaign's runs draw them).
_NOISE_BLOCK = 256


class _NoGains(NamedTuple):
    unused: float


class _NoState(NamedTuple):
    unused: np.ndarray


class _NoLaw:
    """What fills the controller's place in the kernel when no controller flies (the
    ``rotors`` and ``rates`` modes): a law whose step is never called."""

    kind, name = "vehicle", "none"
    compiled = CompiledLaw(step=no_step)

    def compiled_records(self, state, batch):
        return _NoGains(0.0), _NoState(np.zeros((batch, 1)))


def _positive(name, v):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0):
        raise EnvSetupError(f"{name} = {v!r}: expected a finite number > 0")
    return float(v)


def _copy_row(dst, src, b, j):
    """Row ``b`` of every array of the state record ``dst`` from row ``j`` of ``src``."""
    for d, s in zip(dst, src):
        if isinstance(d, tuple):
            _copy_row(d, s, b, j)
        elif isinstance(d, np.ndarray):
            d[b] = s[j]


#: Fewest members a thread of a step is given: below it the threads' hand-off costs more than
#: the step (rotors mode, 2 cores: B = 64 on two threads 2.3·10⁵ env-steps/s, on one 3.6·10⁵).
_MEMBERS_PER_THREAD = 128


class Batch:
    """``num`` members flying ``scenario`` (module docstring).

    Parameters
    ----------
    scenario : Scenario
    num : int
    mode : str
        ``rotors``, ``rates`` or ``residual`` (:mod:`quadsmc.envs.spaces`).
    controller : str, optional
        The residual mode's controller (default ``pid``), built as the benchmark builds it
        (:func:`quadsmc.simulation.loop.build_controller`).
    residual_scale, rate_gain, rate_max : float
    estimates : bool
        Append the controller's estimates to the observation (residual mode).
    reward : dict or RewardWeights, optional
    position_bound : float, optional
        Terminate beyond this position error (m) when it is below the task's divergence bound.
    campaign_seed : int
        The campaign whose runs the episodes are (0: the benchmark's evaluation runs).
    threads : int, optional
        Threads a step splits the members over, as :func:`quadsmc.simulate`'s ``threads``
        (default ``QUADSMC_THREADS``, else every core; the same bits at any number).
    """

    def __init__(self, scenario, num, *, mode="rotors", controller=None,
                 residual_scale=RESIDUAL_SCALE, rate_gain=RATE_GAIN, rate_max=RATE_MAX,
                 estimates=False, reward=None, position_bound=None, campaign_seed=0,
                 threads=None):
        from quadsmc.simulation.loop import build_controller, preview_reference

        if not (isinstance(num, (int, np.integer)) and num >= 1):
            raise EnvSetupError(f"num_envs = {num!r}: expected an integer >= 1")
        try:
            self.mode_code = mode_code(mode)
            self.weights = RewardWeights.of(reward)
            self._w = self.weights.array()
        except ValueError as exc:
            raise EnvSetupError(str(exc)) from None
        try:
            threads_for(1, threads)
        except ValueError as exc:
            raise EnvSetupError(str(exc)) from None
        self.threads, self._split, self._pool = threads, None, None
        if not (isinstance(campaign_seed, (int, np.integer)) and campaign_seed >= 0):
            raise EnvSetupError(f"campaign_seed = {campaign_seed!r}: expected an integer >= 0")
        if controller is not None and self.mode_code != RESIDUAL:
            raise EnvSetupError(f"controller = {controller!r}: only the residual mode flies a "
                                f"controller; mode = {mode!r}")
        if estimates and self.mode_code != RESIDUAL:
            raise EnvSetupError(f"estimates = True: only the residual mode has a controller's "
                                f"estimates to observe; mode = {mode!r}")
        self.scenario, self.num, self.mode = scenario, int(num), mode
        self.campaign_seed = int(campaign_seed)
        plan = scenario.plan()
        self.n_sub, self.dt, self.N = plan.control_every, plan.dt, plan.steps
        self.t = plan.times()
        bound = plan.divergence_bound
        if position_bound is not None:
            bound = min(bound, _positive("position_bound", position_bound))
        self.bound = bound
        nominal = scenario.nominal_params()
        self.S = input_scale(nominal)
        self.u_hover = np.array([self.S[0], 0.0, 0.0, 0.0])
        lo, hi, _ = scenario.actuators.actuators().limits(nominal)
        self.w_lo, self.w_hi = float(np.asarray(lo).ravel()[0]), float(np.asarray(hi).ravel()[0])
        self.KC0 = np.array([float(nominal.Kp), float(nominal.Cd)])
        self.rate_gain = _positive("rate_gain", rate_gain)
        self.rate_max = _positive("rate_max", rate_max)
        self.inertia = np.array([nominal.Ix / nominal.l, nominal.Iy / nominal.l, nominal.Iz],
                                float)
        B = self.num
        if self.mode_code == RESIDUAL:
            self.scale = _positive("residual_scale", residual_scale) * self.S
        elif self.mode_code == RATES:
            self.scale = np.array([4 * self.KC0[0] * self.w_hi ** 2, 0.0, 0.0, 0.0])
        else:
            self.scale = np.zeros(4)
        # the controller of the residual mode, its records one member at a time
        self.ctrl, est_cols = None, []
        n_float, n_bool = 0, 0
        ref = scenario.reference_model().sample(
            self.t, start=np.asarray(scenario.initial.state)[[0, 1, 2, 5]])
        if self.mode_code == RESIDUAL:
            name = controller or "pid"
            try:
                self.ctrl = build_controller(scenario, name)
                # A law that previews (SPEC §15.4) is handed the task's reference, as simulate does
                self.ctrl.set_reference(*preview_reference(scenario, self.ctrl, self.t, ref,
                                                           True))
                form = compiled_form(self.ctrl, B)
            except (ValueError, TypeError) as exc:
                raise EnvSetupError(f"controller = {name!r}: {exc}") from None
            if form is None:
                raise EnvSetupError(f"controller = {name!r}: it has no compiled form; the "
                                    "residual mode runs the controller's compiled step")
            self.form = form
            self.gl = typed.List([slice_record(form.gains, b, b + 1, B, state=False)
                                  for b in range(B)])
            self.sl = typed.List([slice_record(form.state, b, b + 1, B, state=True)
                                  for b in range(B)])
            n_float, n_bool = form.n_float, form.n_bool
            if estimates:
                wanted = set(self.ctrl.estimates().values())
                for sname, is_bool, col, width in form.signals:
                    if sname in wanted and not is_bool:
                        est_cols.extend(range(col, col + max(width, 1)))
        else:
            g, st = records_of(_NoLaw(), None, B)
            self.gl = typed.List([g] * B)
            self.sl = typed.List([slice_record(st, b, b + 1, B, state=True) for b in range(B)])
        self.est = bool(estimates)
        self.est_cols = np.array(est_cols, np.int64)
        self.obs_dim = OBS_BASE + 4 + self.est_cols.size
        self.fsig = np.full((B, n_float + 8), np.nan)
        self.bsig = np.zeros((B, n_bool + 4), bool)
        # every member's arrays, filled by reset_members
        self.nominal = nominal
        m0 = members(scenario, [0], self.campaign_seed, nominal, noise=False)[0]
        rec = m0.plant.compiled()  # a NativeRecord
        KC, G, M, lim, f = rec.KC, rec.G, rec.M, rec.lim, rec.faults
        ideal, priority, A, bw, c = rec.ideal, rec.priority, rec.A, rec.bw, rec.c
        rows = lambda a: np.repeat(a[:1], B, axis=0) if a.shape[0] else a  # noqa: E731
        self._rows = [rows(a) for a in (KC, G, M, lim)]
        self._frows = [rows(np.ascontiguousarray(a)) for a in (f[0], f[1], f[5], f[6])]
        P, P_post, acc, acc_post = self._frows
        self.plant = (*self._rows, ideal, priority, A, bw, c,
                      (P, P_post, f[2], f[3], f[4], acc, acc_post))
        s = len(c)
        dist = m0.plant.disturbance
        self.has_d = not (isinstance(dist, Disturbance) and not dist.exprs)
        self.L = max(m0.plant.block, self.n_sub)
        self.dbuf = np.zeros((B, self.L if self.has_d else 0, s, 6))
        self.d0 = np.zeros(B, np.int64)
        self.dzero = np.zeros((s, 1, 6))
        tau = scenario.delay_steps()
        self.delay_buf = np.zeros((B, tau + 1, 12))
        self.delay_i = np.zeros(B, np.int64)
        self.noise_std = np.ascontiguousarray(scenario.sensors.noise_std, dtype=float)
        self.noisy = bool(np.any(self.noise_std > 0))
        self.nbuf = np.zeros((B, _NOISE_BLOCK if self.noisy else 1, 12))
        self.n_ptr = np.zeros(B, np.int64)
        self.x = np.zeros((B, 12))
        self.xm = np.zeros((B, 12))
        self.omega = np.zeros((B, 4))
        self.k = np.zeros(B, np.int64)
        self.prev = np.zeros((B, 4))
        self.obs = np.zeros((B, self.obs_dim))
        self.reward = np.zeros(B)
        self.code = np.zeros(B, np.int64)
        self.u_cmd, self.u_app, self.u_alloc = (np.zeros((B, 4)) for _ in range(3))
        self.runs = np.zeros(B, np.int64)
        self.members = [m0] * B
        self._ahead = [None] * B  # each member's next run, set up ahead (prefetch)
        self._stages = m0.plant  # its stage times serve every member's disturbance
        self.ref = tuple(np.ascontiguousarray(a, dtype=float) for a in ref)

    # -- episodes ---------------------------------------------------------------------------
    def prefetch(self, bs, runs) -> None:
        """Set up runs ``runs`` ahead, all together (one :func:`~quadsmc.envs.task.members`
        call), for members ``bs`` to start later: :meth:`reset_members` of member ``bs[i]``
        to run ``runs[i]`` then only copies its rows. A member's earlier setup ahead is
        replaced. The same bits as setting the run up at its reset."""
        bs = [int(b) for b in bs]
        if not bs:
            return
        group = members(self.scenario, runs, self.campaign_seed, self.nominal,
                        noise=self.noisy)
        for b, m in zip(bs, group):
            self._ahead[b] = m

    def ahead(self, b) -> int | None:
        """The run member ``b`` has set up ahead (:meth:`prefetch`), or ``None``."""
        m = self._ahead[int(b)]
        return None if m is None else m.run

    def reset_members(self, bs, runs) -> None:
        """Members ``bs`` at the start of runs ``runs`` (their draws, plant, noise,
        controller): the setups :meth:`prefetch` made ahead where they are these runs, the
        others set up now, together."""
        bs, runs = [int(b) for b in bs], [int(r) for r in runs]
        if not bs:
            return
        missing = [i for i, (b, r) in enumerate(zip(bs, runs)) if self.ahead(b) != r]
        if missing:
            self.prefetch([bs[i] for i in missing], [runs[i] for i in missing])
        fresh = None
        if self.ctrl is not None:
            fresh = records_of(self.ctrl, self.ctrl.init(len(bs)), len(bs))[1]
        for i, b in enumerate(bs):
            m, self._ahead[b] = self._ahead[b], None
            rec, (KC, G, M, lim), (P, P_post, acc, acc_post) = m.record, self._rows, self._frows
            f = rec.faults
            self.members[b], self.runs[b] = m, m.run
            start_member(b, m.row, KC, rec.KC, G, rec.G, M, rec.M, lim, rec.lim, P, f[0], P_post,
                         f[1], acc, f[5], acc_post, f[6], self.omega, m.omega0, self.x, m.x0,
                         self.delay_buf, self.delay_i, self.k, self.prev, self.code)
            if self.has_d:
                self._refill_disturbance(b, 0)
            if self.noisy:
                self._refill_noise(b)
            if fresh is not None:
                _copy_row(self.form.state, fresh, b, i)
                self.fsig[b] = np.nan
            measure(b, self.x, self.xm, self.delay_buf, self.delay_i, self.nbuf, self.n_ptr,
                    self.noise_std, self.noisy)
        active = np.zeros(self.num, bool)
        active[bs] = True
        self._observe(active)

    def _parts(self):
        """The members split over :func:`~quadsmc.simulation.compiled.threads_for` threads
        (at most one per :data:`_MEMBERS_PER_THREAD`), as :func:`quadsmc.simulate` splits a
        batch, chosen at the first step: per slice, the arguments of its compiled calls (views
        of every per-member array, the plant's and controller's per-member rows), made once."""
        if self._split is not None:
            return self._split
        n = max(1, min(threads_for(self.num, self.threads), self.num // _MEMBERS_PER_THREAD))
        KC, G, M, lim, ideal, priority, A, bw, c, faults = self.plant
        P, P_post, t_pay, eff, t_loss, acc, acc_post = faults
        parts = []
        for lo, hi in member_slices(self.num, n):
            r = slice(lo, hi)
            plant = (KC[r], G[r], M[r], lim[r], ideal, priority, A, bw, c,
                     (P[r], P_post[r], t_pay, eff, t_loss, acc[r], acc_post[r]))
            gl = self.gl if n == 1 else self.gl[r]
            sl = self.sl if n == 1 else self.sl[r]
            step = (self.k[r], self.t, self.n_sub, self.dt, self.x[r], self.xm[r],
                    self.omega[r], plant, self.dbuf[r], self.d0[r], self.dzero, *self.ref,
                    self.bound, gl, sl, self.fsig[r], self.bsig[r], self.scale, self.w_lo,
                    self.w_hi, self.KC0, self.rate_gain, self.rate_max, self.inertia,
                    self.delay_buf[r], self.delay_i[r], self.nbuf[r], self.n_ptr[r],
                    self.noise_std, self.noisy, self.u_cmd[r], self.u_app[r], self.u_alloc[r],
                    self.code[r])
            head = (self.x[r], self.xm[r], self.k[r], *self.ref, self.u_app[r])
            tail = (self.prev[r], self.code[r], self.S, self.u_hover, self._w,
                    self.dt * self.n_sub, self.reward[r], self.est, self.est_cols, self.fsig[r],
                    self.obs[r])
            parts.append((r, step, head, tail))
        if n > 1 and self._pool is None:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(n - 1)
        self._split = parts
        return parts

    def close(self) -> None:
        """Stop the threads of :meth:`_parts` (a later step starts them again)."""
        if self._pool is not None:
            self._pool.shutdown()
        self._pool, self._split = None, None

    def _step_part(self, part, action, active):
        r, step, head, tail = part
        a, on = action[r], active[r]
        env_step(self.mode_code, a, on, *step)
        finish_rows(on, *head, a, *tail)

    def _refill_disturbance(self, b, i0):
        self.d0[b] = i0
        d = self._stages.stage_disturbances(self.members[b].disturbance, int(i0), self.L, 1)
        self.dbuf[b] = d[:, :, 0, :]

    def _refill_noise(self, b):
        self.nbuf[b] = self.members[b].noise.standard_normal((_NOISE_BLOCK, 12))
        self.n_ptr[b] = 0

    def _observe(self, active):
        observe_rows(active, self.xm, self.k, *self.ref, self.prev, self.est, self.est_cols,
                     self.fsig, self.obs)

    # -- steps ------------------------------------------------------------------------------
    def step(self, action: np.ndarray, active: np.ndarray):
        """One control step of the ``active`` members with ``action`` (B, 4) in [−1, 1].

        Returns ``(terminated, truncated)`` (B,) bool; the observation, reward and
        divergence code are in :attr:`obs`, :attr:`reward`, :attr:`code` (rows of the
        active members).
        """
        if self.noisy:
            for b in np.flatnonzero(active & (self.n_ptr >= _NOISE_BLOCK)):
                self._refill_noise(b)
        if self.has_d:
            ahead = self.k * self.n_sub + self.n_sub > self.d0 + self.L
            for b in np.flatnonzero(active & ahead):
                self._refill_disturbance(b, self.d0[b] + self.L)
        parts = self._parts()
        with compile_errors(self.ctrl.name if self.ctrl is not None else self.mode):
            # members are independent: the same bits on any number of threads; this thread
            # steps the first slice while the pool steps the others
            pending = [self._pool.submit(self._step_part, p, action, active) for p in parts[1:]]
            self._step_part(parts[0], action, active)
            for f in pending:
                f.result()
        terminated = active & (self.code > 0)
        truncated = active & ~terminated & (self.k >= self.N)
        return terminated, truncated

