"""The radial-basis-function network of SPEC §5, eq. (13)–(15), batched over vehicles and channels.

One Gaussian layer shared by every controller that needs a network (NN-FISMC's F̂ and ĝ,
NN-BFTSMC's disturbance estimate, the NN-PD-SMC baseline). The network object holds only the
fixed structure (centres and widths); the weights are arrays of shape ``(B, n_ch, m)`` that
live in each controller's state, so a run is reset or copied with its state (SPEC §1).

Shapes: inputs ``X`` of shape ``(B, n_ch, d)`` (B vehicles, n_ch channels, d inputs per
channel), activations ``ζ`` of shape ``(B, n_ch, m)``, outputs ``V̂ᵀζ`` of shape ``(B, n_ch)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["RBFNetwork", "PAPER_CENTERS", "PAPER_WIDTH"]

#: The paper's centre coordinates a_j (§IV): c_j = (a_j, a_j), m = 5 nodes.
PAPER_CENTERS = (-0.5, -0.25, 0.0, 0.25, 0.5)
#: The paper's width γ_j (§IV).
PAPER_WIDTH = 1.0


# --- compiled row kernels: the only implementation of eq. (13), (14) and the §5 update -----
# The controllers' kernels (NN-FISMC, NN-BFTSMC) call these per vehicle and channel; the
# RBFNetwork methods below loop them over a batch.


@njit(cache=True, nogil=True)
def rbf_activations_row(X, centers, neg_inv_w, out):
    """ζ_j(X) = exp(−‖X − c_j‖² / γ_j), SPEC §5 eq. (13), for one input vector.

    ``X`` (d,), ``centers`` (d, m), ``neg_inv_w`` (m,) = −1/γ_j; writes ``out`` (m,).
    """
    d, m = centers.shape
    for j in range(m):
        r2 = 0.0
        for k in range(d):
            diff = X[k] - centers[k, j]
            r2 += diff * diff
        out[j] = np.exp(r2 * neg_inv_w[j])


@njit(cache=True, nogil=True)
def rbf_output_row(weights, zeta):
    """P̂ = V̂ᵀζ, SPEC §5 eq. (14), for one channel: ``weights``, ``zeta`` (m,)."""
    acc = 0.0
    for j in range(zeta.shape[0]):
        acc += weights[j] * zeta[j]
    return acc


@njit(cache=True, nogil=True)
def rbf_adapt_row(weights, zeta, signal, gain, mu, dt):
    """σ-modified gradient law ``dŴ/dt = ξ (s ζ − μ Ŵ)`` by forward Euler, in place (SPEC §5).

    Written ``Ŵ ← (1 − dt ξ μ) Ŵ + (dt ξ s) ζ`` for one channel: ``weights``, ``zeta`` (m,);
    ``signal`` s (S for V̂ of (26) and Ŵ of (44), S·u for Ŵ of (26)), ``gain`` ξ, ``mu`` μ.
    """
    keep = 1.0 - dt * gain * mu
    step = (dt * gain) * signal
    for j in range(zeta.shape[0]):
        weights[j] = weights[j] * keep + step * zeta[j]


@njit(cache=True, nogil=True)
def _activations_batch(X, centers, neg_inv_w, out):
    B, n, _ = X.shape
    for b in range(B):
        for i in range(n):
            rbf_activations_row(X[b, i], centers, neg_inv_w, out[b, i])


@njit(cache=True, nogil=True)
def _output_batch(weights, zeta, out):
    B, n, _ = zeta.shape
    Bw = weights.shape[0]
    for b in range(B):
        for i in range(n):
            out[b, i] = rbf_output_row(weights[b if Bw > 1 else 0, i], zeta[b, i])


@njit(cache=True, nogil=True)
def _adapt_batch(weights, signal, zeta, gain, mu, dt):
    B, n, _ = weights.shape
    Gg, Gm = gain.shape[0], mu.shape[0]
    for b in range(B):
        for i in range(n):
            rbf_adapt_row(weights[b, i], zeta[b, i], signal[b, i],
                          gain[b if Gg > 1 else 0, i], mu[b if Gm > 1 else 0, i], dt)


class RBFNetwork:
    """Gaussian RBF layer ``ζ_j(X) = exp(−‖X − c_j‖² / γ_j)`` (SPEC §5, eq. (13)).

    Implements SPEC §5: eq. (13) as written (γ_j divides, no factor 2), the output
    P̂ = V̂ᵀζ of (14) and the online forward-Euler weight update of §5.

    Parameters
    ----------
    centers : array_like, optional
        Either a 1-D sequence of m numbers a_j, meaning c_j = (a_j, …, a_j) in every input
        dimension (the paper's form), or a 2-D array of shape ``(d, m)`` whose columns are the
        centres c_j (the layout of the paper's matrix in §IV). Default :data:`PAPER_CENTERS`.
    widths : float or array_like, optional
        γ_j > 0, one number or m numbers. Default 1.
    n_inputs : int
        d, the input dimension (default 2: X_i = [e_i, ė_i]); must match a 2-D ``centers``.

    Attributes
    ----------
    centers : ndarray, shape (d, m)
    widths : ndarray, shape (m,)
    n_nodes : int
        m.

    Examples
    --------
    >>> import numpy as np
    >>> net = RBFNetwork()
    >>> X = np.zeros((3, 4, 2))                      # 3 vehicles, 4 channels, X = [e, ė]
    >>> zeta = net.activations(X)
    >>> zeta.shape, round(float(zeta[0, 0, 2]), 6)   # the centre node (0, 0) fires fully
    ((3, 4, 5), 1.0)
    >>> W = net.zeros(3, 4)
    >>> net.output(W, zeta).shape
    (3, 4)
    """

    def __init__(self, centers=None, widths=PAPER_WIDTH, n_inputs: int = 2):
        if not (isinstance(n_inputs, (int, np.integer)) and n_inputs >= 1):
            raise ValueError(f"n_inputs = {n_inputs!r}: expected an integer >= 1")
        c = np.asarray(PAPER_CENTERS if centers is None else centers, dtype=float)
        if c.ndim == 1:
            c = np.broadcast_to(c, (int(n_inputs), c.size)).copy()
        if c.ndim != 2 or c.shape[0] != n_inputs or c.shape[1] < 1:
            raise ValueError(f"centers = {np.asarray(centers).tolist()!r}: expected m numbers or "
                             f"a ({n_inputs}, m) array whose columns are the centres")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"centers = {c.tolist()!r}: expected finite numbers")
        m = c.shape[1]
        w = np.asarray(widths, dtype=float)
        if w.ndim == 0:
            w = np.full(m, float(w))
        if w.shape != (m,) or not np.all(np.isfinite(w) & (w > 0)):
            raise ValueError(f"widths = {np.asarray(widths).tolist()!r}: expected a number > 0 "
                             f"or {m} numbers > 0")
        self.centers = c
        self.widths = w
        self.n_inputs = int(n_inputs)
        self.n_nodes = m
        # Precomputed for eq. (13): ‖X − c_j‖²/γ_j = Σ_d (X_d − c_dj)² · (1/γ_j).
        self._neg_inv_w = -1.0 / w                 # (m,)

    def activations(self, X):
        """ζ(X) of eq. (13).

        Parameters
        ----------
        X : ndarray, shape (B, n_ch, d)
            Inputs, one d-vector per vehicle and channel.

        Returns
        -------
        ndarray, shape (B, n_ch, m)
            Activations in (0, 1].
        """
        X = np.ascontiguousarray(X, dtype=float)
        if X.ndim != 3 or X.shape[-1] != self.n_inputs:
            raise ValueError(f"X has shape {X.shape}: expected (B, n_ch, {self.n_inputs})")
        out = np.empty(X.shape[:2] + (self.n_nodes,))
        _activations_batch(X, self.centers, self._neg_inv_w, out)
        return out

    def zeros(self, batch: int, n_channels: int):
        """Zero weights of shape ``(batch, n_channels, m)`` (the default initial weights, §5)."""
        return np.zeros((batch, n_channels, self.n_nodes))

    def initial_weights(self, value, batch: int, n_channels: int, name: str = "weights"):
        """Initial weights from a scalar, ``(m,)``, ``(n_ch, m)`` or ``(B, n_ch, m)`` value.

        Returns a new array of shape ``(batch, n_channels, m)``.
        """
        v = np.asarray(value, dtype=float)
        shape = (batch, n_channels, self.n_nodes)
        try:
            out = np.broadcast_to(v, shape).copy()
        except ValueError:
            raise ValueError(f"{name} = {v.tolist()!r}: expected a number or an array "
                             f"broadcastable to (B, n_ch, m) = {shape}") from None
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{name}: expected finite numbers")
        return out

    @staticmethod
    def output(weights, zeta):
        """Network output ``V̂ᵀζ`` per vehicle and channel, eq. (14): shape ``(B, n_ch)``.

        ``weights`` may have one row (shared) or B rows.
        """
        zeta = np.asarray(zeta, dtype=float)
        out = np.empty(zeta.shape[:2])
        _output_batch(np.asarray(weights, dtype=float), zeta, out)
        return out

    def adapt(self, weights, signal, zeta, gain, mu, dt):
        """The σ-modified gradient law ``dŴ/dt = ξ (s ζ − μ Ŵ)`` of SPEC §5, §7, §8, one forward
        Euler step in place.

        ``s`` is the scalar that multiplies ζ per channel (S for V̂ and the NN-BFTSMC and
        NN-PD-SMC weights, S·u for Ŵ of NN-FISMC). Computed as
        ``W ← (1 − dt ξ μ) W + (dt ξ s) ζ`` by :func:`rbf_adapt_row`. ``gain`` and ``mu`` are a
        number, one per channel ``(n_ch,)`` or one row per member ``(B, n_ch)``.
        """
        n = weights.shape[1]
        gain = np.broadcast_to(np.asarray(gain, dtype=float), (1, n) if np.ndim(gain) < 2
                               else (len(gain), n))
        mu = np.broadcast_to(np.asarray(mu, dtype=float), (1, n) if np.ndim(mu) < 2
                             else (len(mu), n))
        _adapt_batch(weights, np.asarray(signal, dtype=float), np.asarray(zeta, dtype=float),
                     gain, mu, float(dt))
        return weights

    def config(self) -> dict:
        """Centres and widths, for recording with results."""
        return {"centers": self.centers.tolist(), "widths": self.widths.tolist()}

    def __repr__(self):
        return f"RBFNetwork(m={self.n_nodes}, d={self.n_inputs})"
