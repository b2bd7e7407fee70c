"""The NLP's decision vector, stage by stage: sizes, index maps, and the split into stages.

Decision variables (k = 0..N-1): ``q_k (n), qd_k (n), att_k (0|1|4), u_k (n),
node joints (2 n M, node_vars only), vb_k (node base twists / omegas, lifted base
rate only), s_k (nodes * nb, fuel only)``; then ``q_N, qd_N, att_N``; then ``T``
(free final time only).  ``M`` is the number of base-rate nodes per interval
(:func:`ffplan.planner.ocp.gauss.nodes_per_interval`).

A stage's *knot state* is ``x_k = (q_k, qd_k, att_k)`` (``nxs``), its *interval
variables* ``u_k`` and the rest (``nus``); the interval functions of the
transcription take ``z = (x_k, x_k+1, u_k[, h])``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ffplan.planner.ocp.structure import OCPStructure

__all__ = ["Variables"]


@dataclass(frozen=True)
class Variables:
    """Sizes and positions of the decision variables of one structure's NLP.

    Attributes:
        n: joints; N: intervals; A: attitude size (0|1|4); M: base-rate nodes per interval.
        nnd: node joint variables per interval (2 n M with ``node_vars``, else 0).
        nvb: lifted base-rate variables per interval (nb M algebraic, na M explicit, else 0).
        ns: fuel slacks per interval (nodes nb with fuel, else 0).
        free_time: whether ``T`` is the last variable.
    """

    n: int
    N: int
    A: int
    M: int
    nnd: int
    nvb: int
    ns: int
    free_time: bool

    @classmethod
    def of(cls, s: OCPStructure, M: int) -> "Variables":
        """The layout of a structure with ``M`` base-rate nodes per interval."""
        ff = s.free_floating
        na = 1 if s.planar else 3
        nvb = 0
        if ff and s.base_rate == "algebraic":
            nvb = s.nb * M
        elif ff and s.base_rate == "explicit":
            nvb = na * M
        return cls(n=s.n, N=s.N, A=s.att_dim, M=M, nnd=2 * s.n * M if (ff and s.node_vars) else 0,
                   nvb=nvb, ns=s.nodes * s.nb if s.fuel else 0, free_time=s.free_time)

    @property
    def nxs(self) -> int:
        """Knot state size: q, qd, att."""
        return 2 * self.n + self.A

    @property
    def nus(self) -> int:
        """Interval variables: u, node joints, lifted base rate, fuel slacks."""
        return self.n + self.nnd + self.nvb + self.ns

    @property
    def nst(self) -> int:
        """Variables of one stage (knot state + interval variables)."""
        return self.nxs + self.nus

    @property
    def nx(self) -> int:
        """All decision variables."""
        return self.N * self.nst + self.nxs + (1 if self.free_time else 0)

    def interval_slices(self) -> dict[str, slice]:
        """Slices of the interval variables ``u_k``: ``u``, ``qn``, ``vb``, ``s``."""
        n, a, b = self.n, self.n + self.nnd, self.n + self.nnd + self.nvb
        return {"u": slice(0, n), "qn": slice(n, a), "vb": slice(a, b), "s": slice(b, self.nus)}

    def index_maps(self) -> dict[str, np.ndarray]:
        """Name -> integer index array: ``q``, ``qd`` (N+1, n), ``att`` (N+1, A), ``u`` (N, n),
        ``qn`` (N, nnd), ``vb`` (N, nvb), ``s`` (N, ns), ``T`` (0|1,)."""
        n, A, nxs, nst, N = self.n, self.A, self.nxs, self.nst, self.N
        base = np.arange(N)[:, None] * nst
        last = N * nst
        sl = self.interval_slices()

        def interval(name):
            return base + nxs + np.arange(sl[name].start, sl[name].stop)

        return {
            "q": np.vstack([base + np.arange(n), last + np.arange(n)[None]]),
            "qd": np.vstack([base + n + np.arange(n), last + n + np.arange(n)[None]]),
            "att": np.vstack([base + 2 * n + np.arange(A), last + 2 * n + np.arange(A)[None]]),
            "u": interval("u"), "qn": interval("qn"), "vb": interval("vb"), "s": interval("s"),
            "T": np.array([self.nx - 1]) if self.free_time else np.zeros(0, dtype=int),
        }

    def split(self, X):
        """``(XK, UK)`` of a variable vector (MX): knot states (nxs, N+1) and interval
        variables (nus, N)."""
        N, nst, nxs = self.N, self.nst, self.nxs
        W = ca.reshape(X[:N * nst], nst, N)
        return ca.horzcat(W[:nxs, :], X[N * nst:N * nst + nxs]), W[nxs:, :]

    def z_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Global variable indices ``(N, nz)`` of the interval arguments
        ``z = (x_k, x_k+1, u_k[, h])`` and their factors ``dx/dz`` (1, or 1/N for h = T/N)."""
        nxs, nst, N = self.nxs, self.nst, self.N
        zi = np.concatenate([np.arange(nxs), nst + np.arange(nxs), nxs + np.arange(self.nus)])
        zf = np.ones(zi.size)
        gi = zi[None, :] + nst * np.arange(N)[:, None]
        if self.free_time:
            gi = np.hstack([gi, np.full((N, 1), self.nx - 1)])
            zf = np.append(zf, 1.0 / N)
        return gi, zf
