"""Results files as NetCDF-4: labelled for xarray and h5py, round trip through load_results."""

import json
import warnings

import h5py
import numpy as np
import pytest

from quadsmc import load_results, load_scenario, simulate
from quadsmc.model.plant import STATE_NAMES
from quadsmc.simulation.results import METRIC_SIGNALS


def _short(name, seconds, **tables):
    sc = load_scenario(name)
    upd = {"simulation": sc.simulation.model_copy(update={"duration": seconds})}
    upd.update({k: getattr(sc, k).model_copy(update=v) for k, v in tables.items()})
    return sc.model_copy(update=upd)


@pytest.fixture(scope="module")
def shaped(tmp_path_factory):
    res = simulate(_short("paper-shaped", 0.3), batch=2, log_signals=True)
    return res, res.save(tmp_path_factory.mktemp("nc") / "run.nc")


def test_xarray_opens_a_labelled_dataset(shaped):
    xr = pytest.importorskip("xarray")
    res, path = shaped
    with xr.open_dataset(path) as ds:
        assert ds.sizes["member"] == 2 and ds.sizes["time"] == res.t.size
        assert ds.sizes["interval"] == res.t.size - 1
        assert list(ds["channel"].values) == ["x", "y", "z", "psi"]
        assert list(ds["signal_att_ref_1"].values) == ["phi", "theta", "psi"]
        np.testing.assert_array_equal(ds["time"].values, res.t)
        for i, name in enumerate(STATE_NAMES):
            assert ds[name].dims == ("member", "time")
            np.testing.assert_array_equal(ds[name].values, res.x[:, :, i])
        assert ds["phi"].attrs["units"] == "rad" and ds["vx"].attrs["units"] == "m s-1"
        assert ds["u4"].attrs["units"] == "N m"
        np.testing.assert_array_equal(ds["ref_written"].sel(channel="x").values,
                                      res.ref_written[:, 0])
        for name, v in {**ds.data_vars, **ds.coords}.items():
            assert v.attrs.get("long_name"), name
            assert "units" in v.attrs, name
        assert ds.attrs["controller"] == "nn-bftsmc+nn-fismc"
        assert ds.attrs["scenario_name"] == "paper-shaped"
        assert ds.attrs["Conventions"].startswith("CF-")
        assert json.loads(ds.attrs["scenario"])["reference"]["prefilter_channels"] == ["x", "y"]


def test_h5py_alone_sees_names_and_units(shaped):
    _, path = shaped
    with h5py.File(path, "r") as f:
        assert f["theta"].attrs["units"] in (b"rad", "rad")
        assert f["signal_att_ref"].dims[1][0].name == "/signal_att_ref_1"


def test_round_trip_keeps_every_array_and_the_metrics(shaped):
    res, path = shaped
    back = load_results(path)
    for name in ("t", "x", "u", "u_cmd", "infeasible", "saturated", "diverged", "ref_written"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name)
    for a, b in zip(back.ref, res.ref):
        np.testing.assert_array_equal(a, b)
    assert set(back.signals) == set(res.signals)
    for k, v in res.signals.items():
        assert back.signals[k].dtype == v.dtype
        np.testing.assert_array_equal(back.signals[k], v, err_msg=k)
    assert back.meta == json.loads(json.dumps(res.meta, default=str))
    assert back.metrics().equals(res.metrics())


def test_rotor_limits_keep_the_commanded_inputs_and_float32_halves_the_file(tmp_path):
    sc = _short("paper-literal", 0.2, actuators={"mode": "rotors"})
    res = simulate(sc)
    assert not np.array_equal(res.u, res.u_cmd)  # the rotors saturate on the raw steps
    full = res.save(tmp_path / "f64.nc")
    half = res.save(tmp_path / "f32.nc", float32=True)
    b64, b32 = load_results(full), load_results(half)
    np.testing.assert_array_equal(b64.u_cmd, res.u_cmd)
    assert b32.x.dtype == np.float64  # read back as float64
    np.testing.assert_allclose(b32.x, res.x, rtol=2 ** -23, atol=1e-30)
    np.testing.assert_allclose(b32.u_cmd, res.u_cmd, rtol=2 ** -23)
    with h5py.File(full) as f, h5py.File(half) as g:
        data = [n for n in f if n in STATE_NAMES or n.startswith("u")]
        assert sum(g[n].id.get_storage_size() for n in data) < 0.6 * sum(
            f[n].id.get_storage_size() for n in data)


def test_default_logging_keeps_what_metrics_and_figures_read():
    """METRIC_SIGNALS, plus the estimates the controller declares and their truths (est_*)."""
    res = simulate(_short("paper-shaped", 0.05))
    declared = res.meta["estimates"]
    assert declared  # NN-FISMC and NN-BFTSMC declare F̂, ĝ, D̂
    assert set(res.signals) == ({"att_ref", "att_ref_raw", "tilt_limited"}  # ideal: no rotor signals
                                 | set(declared) | set(declared.values()))
    assert set(res.signals) <= set(METRIC_SIGNALS) | set(declared) | set(declared.values())
    assert not {"att.S", "u_xy"} & set(res.signals)  # the rest only with log_signals=True


def test_the_earlier_plain_hdf5_layout_still_loads(tmp_path, shaped):
    res, _ = shaped
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as f:
        for name in ("t", "x", "u", "u_cmd", "infeasible", "saturated", "diverged", "diverged_at"):
            f[name] = np.asarray(getattr(res, name))
        for name, arr in zip(("r", "dr", "ddr"), res.ref):
            f[f"ref/{name}"] = arr
        f.create_group("signals")["att_ref"] = res.signals["att_ref"]
        f.attrs.update(controller=res.controller, status=res.status, message=res.message,
                       diverged_reason=json.dumps(res.diverged_reason),
                       meta=json.dumps(res.meta, default=str), format="quadsmc-results-1")
    back = load_results(path)
    np.testing.assert_array_equal(back.x, res.x)
    assert back.controller == res.controller


def test_a_file_of_another_kind_is_refused(tmp_path):
    path = tmp_path / "other.nc"
    with h5py.File(path, "w") as f:
        f["a"] = [1.0]
    with pytest.raises(ValueError, match="format"):
        load_results(path)
    (tmp_path / "text.nc").write_text("not hdf5")
    with pytest.raises(ValueError, match="not an HDF5"):
        load_results(tmp_path / "text.nc")


def test_study_storage_keeps_every_stride_th_instant_and_says_so(tmp_path):
    """STUDY_STORAGE: the stored samples are the run's own (float32), the last instant kept,
    the attributes name the stride, and the reference derivatives read back as NaN."""
    xr = pytest.importorskip("xarray")
    from quadsmc.simulation.results_file import STUDY_STORAGE, stored_instants

    res = simulate(_short("paper-shaped", 0.25))  # 251 instants: 250 is not a multiple of 4
    path = res.save(tmp_path / "s.nc", **STUDY_STORAGE)
    keep = stored_instants(res.t.size, STUDY_STORAGE["stride"])
    assert keep[-1] == res.t.size - 1 and np.all(np.diff(keep)[:-1] == STUDY_STORAGE["stride"])
    back = load_results(path)
    np.testing.assert_array_equal(back.t, res.t[keep])
    np.testing.assert_allclose(back.x, res.x[:, keep], rtol=2 ** -23, atol=1e-30)
    np.testing.assert_allclose(back.u, res.u[:, keep[:-1]], rtol=2 ** -23, atol=1e-30)
    for k, v in res.signals.items():
        np.testing.assert_allclose(back.signals[k], np.asarray(v)[:, keep[:-1]], rtol=2 ** -23,
                                   atol=1e-30, err_msg=k)
    np.testing.assert_allclose(back.ref.r, res.ref.r[keep], rtol=2 ** -23, atol=1e-30)
    assert np.isnan(back.ref.dr).all() and np.isnan(back.ref.ddr).all()
    with pytest.warns(UserWarning, match="one control instant in 4"):
        back.metrics()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_results(res.save(tmp_path / "full.nc")).metrics()  # a full-rate file: no warning
    with xr.open_dataset(path) as ds:
        assert ds.attrs["time_stride"] == 4 and ds.attrs["ref_derivatives_stored"] == "no"
        assert ds.attrs["control_dt"] == pytest.approx(res.t[1] - res.t[0])
        assert "full rate" in ds.attrs["decimation"] and "ref_dot" not in ds
    with pytest.raises(ValueError, match="stride = 0"):
        res.save(tmp_path / "bad.nc", stride=0)


def test_study_storage_costs_under_three_quarters_of_a_byte_per_logged_value(tmp_path):
    """A cheap proxy for `paper-out/` under 30 MB: its 24 runs log about 26 million values
    (20 001 instants × ~55 components); at ≤ 0.75 B each the results files take ≤ 20 MB,
    beside ~9.5 MB of figures and report (0.67 B measured on this 1 s run, 0.60 B on the
    study's 20 s runs)."""
    from quadsmc.simulation.results_file import STUDY_STORAGE

    res = simulate(_short("paper-shaped", 1.0))
    path = res.save(tmp_path / "s.nc", **STUDY_STORAGE)
    logged = (res.x.size + res.u.size + 3 * res.ref.r.size
              + sum(np.asarray(v).size for v in res.signals.values()))
    with h5py.File(path) as f:
        stored = sum(f[n].id.get_storage_size() for n in f if isinstance(f[n], h5py.Dataset))
    assert stored / logged < 0.75
