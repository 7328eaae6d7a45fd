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

__all__ = ["RBFNetwork", "PAPER_CENTERS", "PAPER_WIDTH"]

#: The paper's centre coordinates a_j (§IV): c_j = (a_j, a_j), m = 5 nodes.
PAPER_CENTERS = (-0.5, -0.25, 0.0, 0.25, 0.5)
#: The paper's width γ_j (§IV).
PAPER_WIDTH = 1.0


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
        # Precomputed for activations(): ‖X − c_j‖²/γ_j = Σ_d (X_d − c_dj)² / γ_j.
        self._c = c.T[None, None, :, :]            # (1, 1, m, d)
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
        X = np.asarray(X, dtype=float)
        if X.ndim != 3 or X.shape[-1] != self.n_inputs:
            raise ValueError(f"X has shape {X.shape}: expected (B, n_ch, {self.n_inputs})")
        if self.n_inputs == 2:
            # The common case, in place: two (B, n_ch, m) temporaries in all.
            r2 = X[:, :, 0:1] - self.centers[0]
            np.square(r2, out=r2)
            d1 = X[:, :, 1:2] - self.centers[1]
            np.square(d1, out=d1)
            r2 += d1
        else:
            diff = X[:, :, None, :] - self._c
            r2 = np.einsum("bcmd,bcmd->bcm", diff, diff)
        r2 *= self._neg_inv_w
        return np.exp(r2, out=r2)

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
        """Network output ``V̂ᵀζ`` per vehicle and channel, eq. (14): shape ``(B, n_ch)``."""
        return np.einsum("bcm,bcm->bc", weights, zeta)

    @staticmethod
    def update(weights, rate, dt):
        """Forward-Euler step of the weights, in place: ``W ← W + dt · rate`` (SPEC §5).

        Parameters
        ----------
        weights : ndarray, shape (B, n_ch, m)
            Modified in place (and returned).
        rate : ndarray, shape (B, n_ch, m)
            dŴ/dt from the controller's adaptation law.
        dt : float
            Control step, s.
        """
        weights += dt * rate
        return weights

    @staticmethod
    def sigma_rate(weights, signal, zeta, gain, mu):
        """The σ-modified gradient rate ``ξ (s ζ − μ W)`` used by every law of §7, §8.

        Parameters
        ----------
        weights : ndarray, shape (B, n_ch, m)
        signal : ndarray, shape (B, n_ch)
            The scalar that multiplies ζ per channel: S for V̂ and the NN-BFTSMC weights,
            S·u for Ŵ of NN-FISMC.
        zeta : ndarray, shape (B, n_ch, m)
        gain : float or ndarray, shape (n_ch,)
            ξ per channel.
        mu : float or ndarray, shape (n_ch,)
            σ-modification (leakage) constant μ per channel.

        Returns
        -------
        ndarray, shape (B, n_ch, m)
        """
        gain = np.asarray(gain, dtype=float)
        mu = np.asarray(mu, dtype=float)
        if gain.ndim:
            gain = gain[:, None]
        if mu.ndim:
            mu = mu[:, None]
        return gain * (signal[:, :, None] * zeta - mu * weights)

    def adapt(self, weights, signal, zeta, gain, mu, dt):
        """``W ← W + dt · ξ (s ζ − μ W)`` in place (forward Euler of :meth:`sigma_rate`).

        Same result as ``update(weights, sigma_rate(...), dt)`` up to rounding, computed as
        ``W ← (1 − dt ξ μ) W + (dt ξ s) ζ`` with one temporary.
        """
        gain = np.asarray(gain, dtype=float)
        mu = np.asarray(mu, dtype=float)
        keep = 1.0 - dt * gain * mu
        step = (dt * gain) * signal
        if keep.ndim:
            keep = keep[:, None]
        weights *= keep
        weights += step[:, :, None] * zeta
        return weights

    def config(self) -> dict:
        """Centres and widths, for recording with results."""
        return {"centers": self.centers.tolist(), "widths": self.widths.tolist()}

    def __repr__(self):
        return f"RBFNetwork(m={self.n_nodes}, d={self.n_inputs})"
