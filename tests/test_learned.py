"""The learned residual (quadsmc.controllers.learned) and its trainer (quadsmc.studies.training):
the zero network is its base to the bit, the network against an independent NumPy one, the
policy file's checks, the shipped policy flying, and CMA-ES on a problem with a known optimum."""

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

import quadsmc
from quadsmc.cli import cli
from quadsmc.controllers.learned import (FEATURE_SCALE, Policy, PolicyFileError, _mlp_add,
                                         residual_scale_vector, shipped_policy)
from quadsmc.studies.benchmark import load_task


def _task(seconds=None):
    sc = load_task("step", "quadsmc", quick=True)
    if seconds is None:
        return sc
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": seconds})})


def _flown(sc, policy, batch=3):
    from quadsmc.simulation.loop import build_controller
    from quadsmc.controllers.learned import LearnedResidual

    ctrl = LearnedResidual(build_controller(sc, "pid"), policy, "learned-pid")
    return quadsmc.simulate(sc, ctrl, batch=batch, log_signals=False)


def test_zero_network_is_pid_to_the_bit():
    sc = _task()
    a = quadsmc.simulate(sc, "pid", batch=3, log_signals=False)
    b = _flown(sc, Policy.zeros(8))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_python_and_compiled_paths_agree_to_the_bit(monkeypatch):
    sc = _task(0.2)
    rng = np.random.default_rng(0)
    pol = Policy.from_vectors(rng.normal(0, 0.3, Policy.n_weights(4)), 4)
    compiled = _flown(sc, pol, batch=2)
    monkeypatch.setenv("QUADSMC_COMPILED", "0")
    python = _flown(sc, pol, batch=2)
    assert np.array_equal(compiled.x, python.x) and np.array_equal(compiled.u, python.u)


def test_network_against_numpy():
    """Features and network written again here: SciPy's ZYX rotation, NumPy's tanh."""
    rng = np.random.default_rng(1)
    H, B = 5, 4
    pol = Policy.from_vectors(rng.normal(0, 0.5, (B, Policy.n_weights(H))), H)
    x = rng.normal(0, 0.4, (B, 12))
    r, dr, ddr = (rng.normal(0, 1, (B, 4)) for _ in range(3))
    S = residual_scale_vector(quadsmc.preset("labbadi"), 0.1)
    u = np.zeros((B, 4))
    _mlp_add(x, r, dr, ddr, pol.W1, pol.b1, pol.W2, pol.b2, FEATURE_SCALE, S, u)
    for b in range(B):
        phi, theta, psi = x[b, 3:6]
        R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
        W = np.array([[1, 0, -np.sin(theta)],
                      [0, np.cos(phi), np.sin(phi) * np.cos(theta)],
                      [0, -np.sin(phi), np.cos(phi) * np.cos(theta)]])
        dpsi = (psi - r[b, 3] + np.pi) % (2 * np.pi) - np.pi
        f = np.concatenate([R.T @ (x[b, :3] - r[b, :3]), R.T @ (x[b, 6:9] - dr[b, :3]),
                            [phi, theta, dpsi], W @ x[b, 9:12], R.T @ ddr[b, :3]]) / FEATURE_SCALE
        out = np.tanh(np.tanh(f @ pol.W1[b] + pol.b1[b]) @ pol.W2[b] + pol.b2[b])
        assert np.allclose(u[b], S * out, rtol=1e-12, atol=1e-12)


def test_vectors_round_trip():
    z = np.arange(Policy.n_weights(3), dtype=float)
    assert np.array_equal(Policy.from_vectors(z, 3).vector(), z)
    with pytest.raises(ValueError, match="expected 64 for 3 hidden units"):
        Policy.from_vectors(z[:-1], 3)


def test_the_shipped_policy_loads_and_flies_five_seconds():
    pol = shipped_policy()
    assert pol.meta["command"].startswith("quadsmc train")
    assert "seed" in pol.meta and pol.meta["sha256"] == pol.checksum()
    res = quadsmc.simulate(_task(), "learned-pid", batch=3, log_signals=False)
    assert res.status == "finished" and not res.diverged.any()


def test_damaged_or_misshapen_files_are_named(tmp_path):
    good = tmp_path / "p.npz"
    rng = np.random.default_rng(2)
    Policy.from_vectors(rng.normal(0, 1, Policy.n_weights(4)), 4).save(good, command="x", seed=0)
    assert Policy.load(good).hidden == 4
    with np.load(good) as d:
        arrays = {k: d[k] for k in d.files}
    arrays["W2"] = arrays["W2"] + 1e-9  # the checksum no longer matches
    np.savez(tmp_path / "changed.npz", **arrays)
    with pytest.raises(PolicyFileError, match="changed.npz.*checksum.*damaged"):
        Policy.load(tmp_path / "changed.npz")
    arrays["W2"] = np.zeros((4, 3))
    np.savez(tmp_path / "shape.npz", **arrays)
    with pytest.raises(PolicyFileError, match=r"W2 has shape \(4, 3\); expected \(4, 4\)"):
        Policy.load(tmp_path / "shape.npz")
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:100])
    with pytest.raises(PolicyFileError, match="cut.npz.*cannot read"):
        Policy.load(tmp_path / "cut.npz")
    with pytest.raises(PolicyFileError, match="no such file"):
        Policy.load(tmp_path / "none.npz")


def test_cma_finds_the_minimum_of_rosenbrock():
    from quadsmc.studies.training import cma_minimize

    def rosen(X):
        return (100 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1 - X[:, :-1]) ** 2).sum(axis=1)

    x, f, g, evals, hist = cma_minimize(rosen, np.zeros(4), 0.5, generations=400, seed=3)
    assert np.allclose(x, 1.0, atol=1e-4) and f < 1e-8
    assert evals == g * 8 and all(a >= b for a, b in zip(hist, hist[1:]))


def test_train_cli_names_bad_input():
    res = CliRunner().invoke(cli, ["train", "--tasks", "nope"])
    assert res.exit_code == 2 and res.output.strip().splitlines()[-1].startswith(
        "error: --tasks 'nope': unknown task")
    res = CliRunner().invoke(cli, ["train", "--base", "nope"])
    assert res.exit_code == 2 and "error: " in res.output and "nope" in res.output
