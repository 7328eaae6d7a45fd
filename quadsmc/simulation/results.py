"""Simulation results: :class:`SimResult`, its results file and its metrics table.

A results file is NetCDF-4 with named dimensions, coordinates, units and long names, and the
metadata (scenario, seed, quadsmc version, git commit, controller configuration, parameters)
as attributes; :mod:`quadsmc.simulation.results_file` describes the layout, and
``xarray.open_dataset(path)`` reads it. Files are written to a temporary name and renamed, so
a crash never leaves a half-written file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import warnings
from pathlib import Path

import numpy as np

from quadsmc.simulation import metrics as _m
from quadsmc.controllers.base import Track
from quadsmc._version import git_commit
from quadsmc.integrity import atomic_write

__all__ = ["SimResult", "load_results", "run_metadata", "ERROR_REFERENCES", "METRIC_SIGNALS"]

#: What :meth:`SimResult.errors` measures against: the reference as written (default) or the
#: filtered reference and commands the controller tracks.
ERROR_REFERENCES = ("written", "filtered")

#: The controller signals :meth:`SimResult.metrics` and the figures read; what
#: :func:`quadsmc.simulation.loop` logs by default.
METRIC_SIGNALS = ("att_ref", "att_ref_raw", "tilt_limited", "rotor_saturated", "u_alloc")

_REF_INDEX = {"x": 0, "y": 1, "z": 2, "psi": 3}


def run_metadata(scenario, controller, params, *, seed, batch) -> dict:
    """What a result carries about how it was made."""
    from quadsmc._version import __version__

    return {
        "scenario": scenario.to_dict(),
        "seed": seed,
        "batch": batch,
        "quadsmc_version": __version__,
        "git_commit": git_commit(),
        "controller": controller.config(),
        "nominal_params": scenario.nominal_params().as_dict(),
        "true_params": params.as_dict(),
    }


@dataclass
class SimResult:
    """The logged run of a batch of ``B`` vehicles over ``N`` control steps (SPEC §12).

    Attributes
    ----------
    t : ndarray, shape (N+1,)
        Control times, s.
    x : ndarray, shape (B, N+1, 12)
        States at the control times (a diverged member stays frozen at its last state).
    u, u_cmd : ndarray, shape (B, N, 4)
        Applied and commanded inputs held over each control step.
    ref : Track
        References ``[x, y, z, ψ]`` with derivatives the controller was given (prefiltered on
        the channels the scenario names), arrays of shape ``(N+1, 4)`` or ``(N+1, B, 4)``.
    signals : dict of str to ndarray
        The controller's internal signals, ``(B, N, …)``.
    infeasible, saturated : ndarray of bool, shape (B, N)
        A step needed a negative ω² (SPEC §2) / hit a rotor limit.
    diverged : ndarray of bool, shape (B,)
    diverged_at : ndarray, shape (B,)
        Time of divergence, s (NaN when it did not).
    diverged_reason : list of str
    status : str
        ``"finished"``, ``"partial"`` (some members diverged) or ``"failed"`` (all did).
    message : str
    controller : str
    meta : dict
        Scenario, seed, versions, controller configuration, parameters.
    ref_written : ndarray, optional
        The references as the scenario wrote them (before any prefilter), shape of ``ref.r``;
        default ``ref.r``.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_cmd: np.ndarray
    ref: Track
    signals: dict
    infeasible: np.ndarray
    saturated: np.ndarray
    diverged: np.ndarray
    diverged_at: np.ndarray
    diverged_reason: list
    status: str
    message: str
    controller: str
    meta: dict = field(default_factory=dict)
    ref_written: np.ndarray | None = None

    def __post_init__(self):
        if self.ref_written is None:
            self.ref_written = self.ref.r

    @property
    def success(self) -> bool:
        """True when no member diverged."""
        return self.status == "finished"

    @property
    def batch(self) -> int:
        return self.x.shape[0]

    # -- errors --------------------------------------------------------------------------
    def errors(self, against: str = "written") -> dict[str, np.ndarray]:
        """Tracking errors per channel ``x, y, z, phi, theta, psi``, each ``(B, N+1)``.

        ``against="written"`` (the default metrics): x, y, z, ψ against the reference as the
        scenario wrote it, φ, θ against the raw attitude command of SPEC eq. (9) (signal
        ``att_ref_raw``), what the position loop asked for. ``against="filtered"`` (the
        ``*_filtered`` metrics): against the prefiltered reference the controller was given
        (SPEC §4) and the command filter's output the inner loop tracks (``att_ref``; SPEC
        §11). A controller without a command filter logs only ``att_ref``, which then serves
        both. The command of step k is known after step k, so the last sample repeats the
        previous one. A controller that logs no attitude command gets NaN roll and pitch errors.
        """
        return dict(self._errors(against))

    def _errors(self, against: str):
        """``(channel, error)`` one channel at a time, in :data:`ERROR_CHANNELS` order (a
        large batch then holds one ``(B, N+1)`` error array at a time)."""
        from quadsmc.controllers.base import wrap_angle

        if against not in ERROR_REFERENCES:
            raise ValueError(f"against = {against!r}: expected one of {', '.join(ERROR_REFERENCES)}")
        r = self.ref_written if against == "written" else self.ref.r
        ref = (lambda i: r[:, :, i].T) if r.ndim == 3 else (lambda i: r[None, :, i])  # noqa: E731
        att = self.signals.get("att_ref")
        if against == "written":
            att = self.signals.get("att_ref_raw", att)
        for ch in _m.ERROR_CHANNELS:
            if ch in ("x", "y", "z"):
                i = ("x", "y", "z").index(ch)
                yield ch, self.x[:, :, i] - ref(i)
            elif ch == "psi":
                yield ch, wrap_angle(self.x[:, :, 5] - ref(3))
            elif att is None:
                yield ch, np.full(self.x.shape[:2], np.nan)
            else:
                j = 0 if ch == "phi" else 1
                cmd = np.concatenate([att[:, :, j], att[:, -1:, j]], axis=1)
                yield ch, self.x[:, :, 3 + j] - cmd

    def step_channels(self) -> dict[str, float]:
        """Channels whose reference is a constant (x, y in the paper: steps), with the target.

        Step metrics are computed for every member from its own initial value; a member that
        starts on the target gets NaN (no step).
        """
        sc = self.meta.get("scenario", {}).get("reference", {})
        steps = {}
        for ch in ("x", "y"):
            try:
                steps[ch] = float(sc.get(ch, 0.0))
            except (TypeError, ValueError):
                continue
        return steps

    def metrics(self, member: int | None = None):
        """The SPEC §11 metrics as a long table (see :mod:`quadsmc.simulation.metrics`).

        Columns ``controller, channel, metric, value`` (plus ``member`` when the batch has
        more than one). Error metrics are taken against the reference as written (and the raw
        attitude command); the same metrics with the suffix ``_filtered`` against the filtered
        reference and commands (:meth:`errors`, docs/metrics.md). Performance metrics of a
        diverged member are NaN; its ``diverged`` is 1 and ``diverged_at`` the time. Last come
        the estimation metrics ``est_*`` of every estimate the controller declared
        (:mod:`quadsmc.simulation.estimation`, SPEC §14.3).
        """
        stride = self.meta.get("time_stride", 1)
        if stride > 1:
            warnings.warn(f"run of {self.controller!r} was stored at one control instant in "
                          f"{stride}: its metrics approximate the full-rate ones (effort, "
                          "chattering, peaks and fractions most)", UserWarning, stacklevel=2)
        t = self.t
        members = range(self.batch) if member is None else [member]
        bad = self.diverged
        per: dict[tuple[str, str], np.ndarray] = {}
        # Rows made contiguous: NumPy's summation order follows the memory layout, and a
        # member's metrics must not depend on the batch it was simulated in.
        row = np.ascontiguousarray
        for against, suffix in (("written", ""), ("filtered", _m.FILTERED_SUFFIX)):
            for ch, e in self._errors(against):
                for k, v in _m.error_metrics(t, row(e)).items():
                    per[(ch, k + suffix)] = v
        for ch, target in self.step_channels().items():
            y = row(self.x[:, :, _REF_INDEX[ch]])
            for k, v in _m.step_metrics(t, y, target=target).items():
                per[(ch, k)] = v
        tu = t[:-1]
        for i, ch in enumerate(_m.INPUT_CHANNELS):
            for k, v in _m.input_metrics(tu, row(self.u[:, :, i])).items():
                per[(ch, k)] = v
        for key in per:
            per[key] = np.where(bad, np.nan, per[key])
        per[("all", "infeasible_fraction")] = _m.fraction(self.infeasible)
        tl = self.signals.get("tilt_limited")
        per[("all", "tilt_limited_fraction")] = (_m.fraction(tl.astype(bool)) if tl is not None
                                                 else np.zeros(self.batch))
        rs = self.signals.get("rotor_saturated")
        if rs is not None:  # rotors (SPEC §14.1): what the allocation changed
            rs = rs.astype(bool)
            per[("all", "saturated_fraction")] = _m.fraction(self.saturated)
            for i in range(rs.shape[2]):
                per[(f"rotor{i + 1}", "saturated_fraction")] = _m.fraction(rs[:, :, i])
            ua = self.signals.get("u_alloc", self.u)
            for i, ch in enumerate(_m.INPUT_CHANNELS):
                per[(ch, "allocation_error")] = _m.allocation_error(row(ua[:, :, i]),
                                                                    row(self.u_cmd[:, :, i]))
        per[("all", "diverged")] = bad.astype(float)
        per[("all", "diverged_at")] = self.diverged_at
        from quadsmc.simulation.estimation import estimation_rows

        # After the SPEC §11 rows, so that those keep their order (SPEC §14.3).
        for key, v in estimation_rows(self).items():
            per[key] = np.where(bad, np.nan, v)
        rows = []
        for b in members:
            for (ch, metric), v in per.items():
                row = {"controller": self.controller, "channel": ch, "metric": metric}
                if self.batch > 1:
                    row["member"] = b
                row["value"] = float(v[b])
                rows.append(row)
        return _m.to_long(rows)

    def member(self, i: int, meta_scenario=None) -> "SimResult":
        """Batch member ``i`` as a single-member result (with its own scenario, if given)."""
        pick = lambda a: a[i:i + 1]  # noqa: E731
        ref = Track(*(a[:, i] if a.ndim == 3 else a for a in self.ref))
        written = self.ref_written[:, i] if self.ref_written.ndim == 3 else self.ref_written
        meta = dict(self.meta)
        if meta_scenario is not None:
            meta["scenario"] = meta_scenario.to_dict()
            meta["seed"] = meta_scenario.simulation.seed
        for key in ("true_params",):
            if key in meta:
                meta[key] = {k: (v[i] if isinstance(v, list) and len(v) == self.batch else v)
                             for k, v in meta[key].items()}
        meta["batch"] = 1
        diverged = self.diverged[i:i + 1]
        return SimResult(t=self.t, x=pick(self.x), u=pick(self.u), u_cmd=pick(self.u_cmd), ref=ref,
                         ref_written=written,
                         signals={k: pick(v) for k, v in self.signals.items()},
                         infeasible=pick(self.infeasible), saturated=pick(self.saturated),
                         diverged=diverged, diverged_at=self.diverged_at[i:i + 1],
                         diverged_reason=self.diverged_reason[i:i + 1],
                         status="failed" if diverged[0] else "finished",
                         message=self.diverged_reason[i], controller=self.controller, meta=meta)

    # -- conversions ----------------------------------------------------------------------
    def to_pandas(self, member: int = 0):
        """One member's time series as a DataFrame indexed by time (states, inputs, references)."""
        import pandas as pd

        from quadsmc.model.plant import STATE_NAMES

        data = {name: self.x[member, :, i] for i, name in enumerate(STATE_NAMES)}
        for i in range(4):
            data[f"u{i + 1}"] = np.append(self.u[member, :, i], np.nan)
        for i, ch in enumerate(("x", "y", "z", "psi")):
            data[f"{ch}_ref"] = self.ref.r[:, i]
        return pd.DataFrame(data, index=pd.Index(self.t, name="t"))

    # -- files ----------------------------------------------------------------------------
    def save(self, path, *, float32: bool = False, stride: int = 1,
             ref_derivatives: bool = True) -> Path:
        """Write the NetCDF-4 results file (:mod:`quadsmc.simulation.results_file`) atomically, and its
        SHA-256 sidecar (:func:`quadsmc.integrity.write_checksum`).

        ``float32=True`` stores the floating-point arrays in single precision (half the size);
        ``stride=s`` stores one control instant in ``s`` (and the last), the file's attributes
        saying so; ``ref_derivatives=False`` leaves out ``ref_dot`` and ``ref_ddot`` (read back
        as NaN). :data:`quadsmc.simulation.results_file.STUDY_STORAGE` is what the studies use.
        Returns the path.
        """
        from quadsmc.integrity import write_checksum
        from quadsmc.simulation.results_file import write_results

        path = atomic_write(Path(path), lambda tmp: write_results(
            self, tmp, float32=float32, stride=stride, ref_derivatives=ref_derivatives))
        write_checksum(path)
        return path


def load_results(path) -> SimResult:
    """Read a results file written by :meth:`SimResult.save` (either layout).

    The file is first checked against its recorded SHA-256 (its sidecar or its folder's
    ``run.json``, :func:`quadsmc.integrity.verify_file`); a file with no recorded checksum
    is read unchecked.

    Raises
    ------
    quadsmc.integrity.IntegrityError
        The file does not match its checksum (damaged or changed); the message names it.
    ValueError
        The file is missing, unreadable or not a quadsmc results file; the message names
        the path and the cause.
    """
    import json

    from quadsmc.integrity import verify_file
    from quadsmc.simulation.results_file import read_results

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"results file {str(path)!r}: no such file")
    verify_file(path)
    try:
        return SimResult(**read_results(path))
    except (OSError, KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("results file"):
            raise
        raise ValueError(f"results file {str(path)!r}: unreadable ({type(exc).__name__}: "
                         f"{exc}); expected a file written by SimResult.save") from None
