"""se3's feedforward (docs/baselines.md, CHANGELOG.md): the linearised closed form of
how velocity noise reaches the desired angular acceleration α_d, per feedforward mode."""

import numpy as np
import pytest

from quadsmc.controllers import Track
from quadsmc.controllers.se3 import SE3
from quadsmc.model.vehicles import preset

DT, SIGMA_V, KR, KOMEGA, KV = 2e-3, 0.05, 225.0, 30.0, 4.0


def _alpha_pitch(feedforward, steps=60, batch=200, seed=0):
    """α_d about the body y axis at hover on the reference, white noise on the measured v_x."""
    p = preset("labbadi")
    ctrl = SE3(p, DT, kv=KV, kR=KR, kOmega=KOMEGA, feedforward=feedforward)
    st = ctrl.init(batch)
    rng = np.random.default_rng(seed)
    ref = Track(np.array([[0.0, 0.0, 1.0, 0.0]]), np.zeros((1, 4)), np.zeros((1, 4)))
    out = []
    for _ in range(steps):
        x = np.zeros((batch, 12))
        x[:, 2] = 1.0
        x[:, 6] = SIGMA_V * rng.standard_normal(batch)
        _, st = ctrl.step(0.0, x, ref, st)
        out.append(st.signals["alpha_d"][:, 1].copy())
    return np.array(out[3:]), p     # past the two steps without a full feedforward history


def _sigma_b(p):
    """Tilt jitter of b3d: F_x = m0 (−k_v + K_x/m0) δv_x (the drift −K_x v_x/m0 at the
    measured v), over F_z = m0 g."""
    return abs(KV - p.Kx / p.m) * SIGMA_V / p.g


def test_reference_feedforward_leaves_only_the_feedback_path():
    """R_d,ff holds no measurement, so Ω_d = Ω̇_d = 0 and α_d,y = k_R b3d,x: std k_R σ_b."""
    a, p = _alpha_pitch("reference")
    assert a.std() == pytest.approx(KR * _sigma_b(p), rel=0.03)


def test_feedback_feedforward_differences_the_noise_twice():
    """Differencing the feedback's R_d: α = (k_R + k_Ω/dt + 1/dt²) b_k − (k_Ω/dt + 2/dt²) b_{k−1}
    + b_{k−2}/dt², white b: the old behaviour, ~1/dt² times the noise (σ_v = 0.05 m/s:
    ~10⁴ rad/s², what made se3 diverge on the benchmark's `noisy`)."""
    a, p = _alpha_pitch("feedback")
    c = np.array([KR + KOMEGA / DT + 1 / DT**2, -(KOMEGA / DT + 2 / DT**2), 1 / DT**2])
    expected = _sigma_b(p) * np.sqrt(np.sum(c**2))
    assert a.std() == pytest.approx(expected, rel=0.03)
    assert expected > 1e4


def test_feedforward_true_and_false_name_reference_and_off():
    p = preset("labbadi")
    assert SE3(p, DT, feedforward=True).gains.feedforward == "reference"
    assert SE3(p, DT, feedforward=False).gains.feedforward == "off"
    with pytest.raises(ValueError, match="feedforward"):
        SE3(p, DT, feedforward="lee")
