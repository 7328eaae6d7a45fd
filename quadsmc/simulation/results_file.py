"""The results file: a :class:`~quadsmc.SimResult` as NetCDF-4, labelled for other tools.

A results file is a NetCDF-4 file (HDF5 underneath, written with ``h5netcdf``) following the
CF conventions where they apply, so ``xarray.open_dataset(path)`` gives a labelled dataset and
h5py, ``ncdump``, MATLAB or Panoply read it with names and units:

- dimensions ``member`` (B vehicles), ``time`` (N+1 control instants), ``interval`` (the N
  control intervals, each labelled by its start time; inputs are held over them),
  ``channel`` (``x, y, z, psi``: the reference channels) and one per signal component;
- one variable per state (``x``, ``y``, ``z``, ``phi``, …, ``p_psi``: each ``(member,
  time)`` with its own ``units``), per input (``u1``…``u4`` applied, ``u1_cmd``…``u4_cmd``
  commanded: ``(member, interval)``; the commanded ones are left out when they equal the
  applied ones, as with ideal actuators, and the attribute ``u_cmd_equals_u`` says so), the references ``ref``, ``ref_dot``, ``ref_ddot`` (what
  the controller was given) and ``ref_written`` (as the scenario wrote it; left out when it
  equals ``ref``, attribute ``ref_written_equals_ref``), each ``(channel, time)`` or
  ``(member, channel, time)``; flags ``infeasible``, ``saturated``
  (``(member, interval)``, 0/1), ``diverged``, ``diverged_at``, ``diverged_reason``
  (``(member,)``) and the logged controller signals as ``signal_<name>``, ``(member,
  [component…,] interval)``;
- every variable carries ``units`` and ``long_name``; the metadata are global attributes
  (``controller``, ``status``, ``message``, ``scenario_name``, ``seed``, ``batch``,
  ``quadsmc_version``, ``git_commit``, and JSON strings ``scenario``, ``controller_config``,
  ``nominal_params``, ``true_params``, ``plant``, …).

Arrays are gzip-compressed with byte shuffling, chunked per member along time; floats are
float64 by default, float32 on request (half the size, about 7 significant digits).

Two more reductions are on request, and the studies use them (:data:`STUDY_STORAGE`):

- ``stride = s``: only one control instant in s is stored (and the last one), the inputs,
  flags and signals at the start of each stored interval, sampled, not averaged. The global
  attributes ``time_stride`` (s), ``control_dt`` (the run's step, s) and ``decimation`` (a
  sentence) say so. Metrics computed from such a file are approximations of the full-rate
  ones (effort, chattering, peaks and fractions most of all); the studies compute theirs
  from the full-rate arrays before storing.
- ``ref_derivatives = False``: ``ref_dot`` and ``ref_ddot`` (the controller's inputs, which
  no metric or figure reads and the scenario in the attributes reproduces) are left out;
  the attribute ``ref_derivatives_stored = "no"`` says so and reading gives NaN for them.

Files of the earlier plain-HDF5 layout (``format = "quadsmc-results-1"``) are still read.
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["FORMAT", "STUDY_STORAGE", "read_results", "stored_instants", "write_results"]

#: Value of the global attribute ``format``.
FORMAT = "quadsmc-results-2"

_STATES = (("x", "m", "position x (inertial, up is z)"), ("y", "m", "position y"),
           ("z", "m", "altitude z"), ("phi", "rad", "roll angle φ"),
           ("theta", "rad", "pitch angle θ"), ("psi", "rad", "yaw angle ψ"),
           ("vx", "m s-1", "velocity ẋ"), ("vy", "m s-1", "velocity ẏ"),
           ("vz", "m s-1", "velocity ż"), ("p_phi", "rad s-1", "roll rate φ̇"),
           ("p_theta", "rad s-1", "pitch rate θ̇"), ("p_psi", "rad s-1", "yaw rate ψ̇"))
_INPUTS = (("u1", "N", "total thrust u1"), ("u2", "N", "roll force difference u2"),
           ("u3", "N", "pitch force difference u3"), ("u4", "N m", "yaw moment u4"))
_REF_UNITS = "m, m, m, rad for channel x, y, z, psi"
_CHANNELS = ("x", "y", "z", "psi")
#: Known controller signals: name → (units, long name, component names).
_SIGNALS = {
    "att_ref": ("rad", ("attitude command after the command filter (SPEC §4 step 5), what the "
                        "inner loop tracks"), ("phi", "theta", "psi")),
    "att_ref_raw": ("rad", "attitude command of SPEC eq. (9) before the command filter",
                    ("phi", "theta", "psi")),
    "tilt_limited": ("1", "the tilt limit scaled the position loop's output (SPEC §4), 0/1", ()),
    "u1_div": ("N", "thrust the position loop divides by, floored at u1_min (SPEC §4)", ()),
    "u_xy": ("1", "virtual position inputs u_x, u_y (SPEC §4)", ("x", "y")),
}
_SIG_COMPONENTS = {4: ("z", "phi", "theta", "psi"), 2: ("x", "y")}
_META_SCALARS = ("seed", "batch", "quadsmc_version", "git_commit")
_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}

#: How the studies store their runs (``quadsmc paper``, ``paper-rotors``): float32, every
#: 4th control instant (250 Hz of the paper's 1 kHz; the figures draw at most 2500 points a
#: line, so a 20 s run redrawn from its file keeps their resolution), no reference
#: derivatives. About a seventh of the float64 full-rate file.
STUDY_STORAGE = {"float32": True, "stride": 4, "ref_derivatives": False}


def _signal_info(name: str, arr: np.ndarray) -> tuple[str, str, tuple]:
    base = name.rpartition(".")[2]
    if name in _SIGNALS:
        return _SIGNALS[name]
    comps = _SIG_COMPONENTS.get(arr.shape[2], ()) if arr.ndim == 3 else ()
    return ("see the controller's docstring",
            f"controller signal {name!r} ({base}; listed in the controller's docstring)", comps)


def stored_instants(n_instants: int, stride: int) -> np.ndarray:
    """Indices of the control instants a file with ``stride`` keeps: every ``stride``-th and
    the last.

    >>> stored_instants(11, 4).tolist()
    [0, 4, 8, 10]
    """
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride = {stride!r}: expected a whole number ≥ 1 (1 stores every "
                         "control instant)")
    idx = np.arange(0, n_instants, stride)
    return idx if idx[-1] == n_instants - 1 else np.append(idx, n_instants - 1)


def write_results(result, path, *, float32: bool = False, stride: int = 1,
                  ref_derivatives: bool = True) -> None:
    """Write ``result`` to ``path`` as NetCDF-4 (the caller makes it atomic).

    Parameters
    ----------
    result : SimResult
    path : path
        File to create (overwritten).
    float32 : bool
        Store floating-point arrays as float32 instead of float64.
    stride : int
        Store every ``stride``-th control instant and the last (:func:`stored_instants`);
        1 stores all.
    ref_derivatives : bool
        Store ``ref_dot`` and ``ref_ddot``.
    """
    import h5netcdf
    import h5py

    fdt = np.float32 if float32 else np.float64
    keep = stored_instants(result.x.shape[1], stride)
    steps = keep[:-1]  # the stored intervals, each labelled by its start
    full_t = np.asarray(result.t)
    B, n1 = result.x.shape[0], keep.size
    n = n1 - 1
    chunk_t = min(n1, 1 << 17)  # whole runs up to 131 s at 1 kHz: fewer, better-packed chunks

    with h5netcdf.File(path, "w") as f:
        f.dimensions = {"member": B, "time": n1, "interval": n, "channel": 4}

        def var(name, dims, data, units, long_name, dtype=None, **attrs):
            data = np.asarray(data)
            dtype = dtype or (fdt if data.dtype.kind == "f" else data.dtype)
            opts = {}
            if data.size > 64:
                chunks = tuple(1 if d == "member" else min(s, chunk_t) if d in ("time", "interval")
                               else s for d, s in zip(dims, data.shape))
                opts = dict(_COMPRESS, chunks=chunks)
            v = f.create_variable(name, dims, dtype=dtype, data=data.astype(dtype, copy=False),
                                  **opts)
            v.attrs.update(units=units, long_name=long_name, **attrs)
            return v

        def names(dim, values, long_name):
            v = f.create_variable(dim, (dim,), dtype=h5py.string_dtype(),
                                  data=np.array(values, dtype=object))
            v.attrs.update(long_name=long_name, units="1")

        every = "" if stride == 1 else f" (one in {stride} stored, and the last)"
        var("time", ("time",), full_t[keep], "s", "control instant t_k = k dt_c" + every,
            dtype=np.float64)
        var("interval", ("interval",), full_t[steps], "s",
            "start of the control interval; inputs are held over [t_k, t_k+1)"
            + ("" if stride == 1 else ", stored at its start (sampled)"), dtype=np.float64)
        var("member", ("member",), np.arange(B), "1", "batch member (vehicle)", dtype=np.int32)
        names("channel", _CHANNELS, "reference channel")
        for i, (name, units, long_name) in enumerate(_STATES):
            var(name, ("member", "time"), result.x[:, keep, i], units, long_name + " (SPEC §1)")
        same = np.array_equal(result.u, result.u_cmd, equal_nan=True)
        for i, (name, units, long_name) in enumerate(_INPUTS):
            var(name, ("member", "interval"), result.u[:, steps, i], units,
                long_name + " as applied (SPEC §2)"
                + (" = as commanded by the controller" if same else ""))
            if not same:
                var(f"{name}_cmd", ("member", "interval"), result.u_cmd[:, steps, i], units,
                    long_name + " as commanded by the controller")
        # Stored channel-major (time last): each channel's samples sit together and compress.
        per_member = result.ref.r.ndim == 3
        ref_dims = ("member", "channel", "time") if per_member else ("channel", "time")
        ref_layout = (1, 2, 0) if per_member else (1, 0)
        written_same = np.array_equal(result.ref.r, result.ref_written, equal_nan=True)
        refs = [("ref", result.ref.r, "reference given to the controller (prefiltered on the "
                 "channels the scenario names)" + (" = as written" if written_same else "")),
                ("ref_dot", result.ref.dr, "first time derivative of ref"),
                ("ref_ddot", result.ref.ddr, "second time derivative of ref")]
        if not ref_derivatives:
            refs = refs[:1]
        if not written_same:
            refs.append(("ref_written", result.ref_written,
                         "reference as the scenario wrote it (before any prefilter)"))
        for name, arr, what in refs:
            suffix = {"ref": "", "ref_dot": " s-1", "ref_ddot": " s-2", "ref_written": ""}[name]
            units = _REF_UNITS + (f", each per{suffix.strip()}" if suffix else "")
            var(name, ref_dims, np.transpose(np.asarray(arr)[keep], ref_layout), units, what)
        flags = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "no yes"}
        var("infeasible", ("member", "interval"), result.infeasible[:, steps].astype(np.int8),
            "1", "the command needed a negative squared rotor speed (SPEC §2)", **flags)
        var("saturated", ("member", "interval"), result.saturated[:, steps].astype(np.int8), "1",
            "a rotor limit was hit", **flags)
        var("diverged", ("member",), result.diverged.astype(np.int8), "1",
            "the member diverged and was frozen (SPEC §11)", **flags)
        var("diverged_at", ("member",), result.diverged_at, "s",
            "time of divergence (NaN: did not diverge)", dtype=np.float64)
        v = f.create_variable("diverged_reason", ("member",), dtype=h5py.string_dtype(),
                              data=np.array(result.diverged_reason, dtype=object))
        v.attrs.update(units="1", long_name="why the member stopped")
        for name, arr in result.signals.items():
            arr = np.asarray(arr)[:, steps]
            units, long_name, comps = _signal_info(name, arr)
            # Components before time (stored channel-major, as the references).
            dims = ["member"]
            for k in range(2, arr.ndim):
                dim = f"signal_{name}_{k - 1}"
                f.dimensions[dim] = arr.shape[k]
                if k == 2 and len(comps) == arr.shape[k]:
                    names(dim, comps, f"component of signal {name}")
                dims.append(dim)
            dims.append("interval")
            data = np.moveaxis(arr, 1, -1)
            if arr.dtype == bool:
                var(f"signal_{name}", tuple(dims), data.astype(np.int8), units, long_name,
                    signal=name, dtype_in_memory="bool", **flags)
            else:
                var(f"signal_{name}", tuple(dims), data, units, long_name, signal=name)

        meta = result.meta
        scenario = meta.get("scenario", {})
        attrs = {
            "Conventions": "CF-1.10",
            "title": f"quadsmc run: {scenario.get('name', '')} / {result.controller}",
            "format": FORMAT,
            "controller": result.controller,
            "status": result.status,
            "message": result.message,
            "scenario_name": str(scenario.get("name", "")),
            "float_precision": "float32" if float32 else "float64",
            "u_cmd_equals_u": "yes" if same else "no",
            "ref_written_equals_ref": "yes" if written_same else "no",
            "ref_derivatives_stored": "yes" if ref_derivatives else "no",
            "time_stride": int(stride),
            "control_dt": float(full_t[1] - full_t[0]) if full_t.size > 1 else 0.0,
        }
        if stride > 1:
            attrs["decimation"] = (
                f"one in {stride} of the run's {full_t.size} control instants is stored (and "
                "the last); inputs, flags and signals are sampled at the start of each stored "
                "interval, not averaged. Metrics computed from this file approximate the "
                "full-rate ones (effort, chattering, peaks and fractions most); the study's "
                "metrics.csv was computed at the full rate before storing.")
        for key in _META_SCALARS:
            if meta.get(key) is not None:
                attrs[key] = meta[key]
        for key, value in meta.items():
            if key not in _META_SCALARS:
                attrs["controller_config" if key == "controller" else key] = json.dumps(
                    value, default=str)
        attrs["meta_keys"] = json.dumps(list(meta))
        f.attrs.update(attrs)


def _read_legacy(path) -> dict:
    """The plain-HDF5 layout ``quadsmc-results-1`` as keyword arguments of SimResult."""
    import h5py

    from quadsmc.scenario.references import Track

    with h5py.File(path, "r") as f:
        arrays = {name: f[name][()] for name in ("t", "x", "u", "u_cmd", "infeasible",
                                                  "saturated", "diverged", "diverged_at")}
        ref = Track(*(f["ref"][n][()] for n in ("r", "dr", "ddr")))
        signals = {name: f["signals"][name][()] for name in f["signals"]}
        attrs = dict(f.attrs)
    return dict(ref=ref, signals=signals, controller=str(attrs["controller"]),
                status=str(attrs["status"]), message=str(attrs["message"]),
                diverged_reason=json.loads(attrs["diverged_reason"]),
                meta=json.loads(attrs["meta"]), **arrays)


def read_results(path) -> dict:
    """Read a results file into the keyword arguments of :class:`~quadsmc.SimResult`.

    Raises
    ------
    ValueError
        If the file is not a quadsmc results file.
    """
    import h5netcdf
    import h5py

    from quadsmc.scenario.references import Track

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
    except OSError as exc:
        raise ValueError(f"results file {str(path)!r}: not an HDF5/NetCDF-4 file ({exc}); "
                         "expected a results file written by quadsmc") from None
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt == "quadsmc-results-1":
        return _read_legacy(path)
    if fmt != FORMAT:
        raise ValueError(f"results file {str(path)!r}: format {fmt!r}; expected {FORMAT!r}")

    def text(v):
        return v.decode() if isinstance(v, bytes) else str(v)

    with h5netcdf.File(path, "r") as f:
        v = f.variables
        get = lambda name: v[name][...].astype(np.float64)
        x = np.stack([get(name) for name, _, _ in _STATES], axis=-1)
        u = np.stack([get(name) for name, _, _ in _INPUTS], axis=-1)
        u_cmd = (u.copy() if text(f.attrs.get("u_cmd_equals_u", "no")) == "yes" else
                 np.stack([get(f"{name}_cmd") for name, _, _ in _INPUTS], axis=-1))
        def get_ref(name):
            arr = get(name)
            return np.transpose(arr, (2, 0, 1) if arr.ndim == 3 else (1, 0))

        r = get_ref("ref")
        ref = (Track(r, get_ref("ref_dot"), get_ref("ref_ddot")) if "ref_dot" in v
               else Track(r, np.full_like(r, np.nan), np.full_like(r, np.nan)))
        signals = {}
        for name, var in v.items():
            if name.startswith("signal_") and "signal" in var.attrs:
                arr = np.moveaxis(var[...], -1, 1)
                signals[text(var.attrs["signal"])] = (arr.astype(bool) if text(
                    var.attrs.get("dtype_in_memory", "")) == "bool" else arr.astype(np.float64))
        a = dict(f.attrs)
        meta = {}
        for key in json.loads(text(a["meta_keys"])):
            if key in _META_SCALARS:
                val = a.get(key)
                meta[key] = val.item() if isinstance(val, np.generic) else (
                    text(val) if isinstance(val, (bytes, str)) else val)
            else:
                meta[key] = json.loads(text(a["controller_config" if key == "controller" else key]))
        if int(a.get("time_stride", 1)) > 1:  # SimResult.metrics says its figures approximate
            meta["time_stride"] = int(a["time_stride"])
        written = (ref.r.copy() if text(a.get("ref_written_equals_ref", "no")) == "yes"
                   else get_ref("ref_written"))
        return {"t": v["time"][...], "x": x, "u": u, "u_cmd": u_cmd, "ref": ref,
                "ref_written": written, "signals": signals,
                "infeasible": v["infeasible"][...].astype(bool),
                "saturated": v["saturated"][...].astype(bool),
                "diverged": v["diverged"][...].astype(bool), "diverged_at": get("diverged_at"),
                "diverged_reason": [text(s) for s in v["diverged_reason"][...]],
                "status": text(a["status"]), "message": text(a["message"]),
                "controller": text(a["controller"]), "meta": meta}
