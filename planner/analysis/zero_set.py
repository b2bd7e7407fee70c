"""Small numerics on zero sets and extrema in a box (plain numpy: scipy is not a dependency).

* :func:`find_root` — a bracketed scalar root (Illinois regula falsi + bisection);
* :func:`project_to_zero_set` — bounded Levenberg-Marquardt onto ``res(x) = 0``;
* :func:`newton_to_zero_set` — minimum-norm Gauss-Newton with an active set on the box;
* :func:`bounded_extremum` — projected gradient descent on a scalar in a box;
* :func:`slide_extreme` — along the zero set of a scalar to a local extremum of another.

Derivatives are finite differences (:func:`central_gradient` or one-sided inside the methods).
The singular-set searches (:mod:`ffplan.planner.analysis.singular_grid`,
:mod:`~ffplan.planner.analysis.singular_sampled`, :mod:`~ffplan.planner.analysis.singular_traced`)
are built on them.
"""
from __future__ import annotations

import numpy as np

__all__ = ["find_root", "project_to_zero_set", "newton_to_zero_set", "bounded_extremum",
           "central_gradient", "slide_extreme"]


def find_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None,
              xtol: float = 1e-14, maxiter: int = 200) -> float:
    """A root of ``f`` in ``[a, b]`` with ``f(a) f(b) <= 0`` (Illinois regula falsi + bisection)."""
    fa = f(a) if fa is None else fa
    fb = f(b) if fb is None else fb
    if fa == 0:
        return a
    if fb == 0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError("find_root: no sign change on the bracket")
    side = 0
    for it in range(maxiter):
        if abs(b - a) <= xtol * (1 + abs(a) + abs(b)):
            break
        c = (a * fb - b * fa) / (fb - fa) if it % 4 != 3 else 0.5 * (a + b)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0:
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return a if abs(fa) < abs(fb) else b


def project_to_zero_set(res, x0, lower, upper, maxiter: int = 60, h: float = 1e-7,
                        tol: float = 1e-15) -> np.ndarray:
    """Bounded Levenberg-Marquardt on ``res(x) -> (C,)`` from ``x0`` (finite-difference Jacobian).

    Returns the last iterate (inside ``[lower, upper]``); the caller checks the residual.
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    r = res(x)
    f = float(r @ r)
    lam = 1e-3
    n = len(x)
    for _ in range(maxiter):
        if f < tol:
            break
        Jr = np.empty((len(r), n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            Jr[:, k] = (res(np.clip(x + e, lower - 1, upper + 1)) - r) / h
        g = Jr.T @ r
        JtJ = Jr.T @ Jr
        improved = False
        for _ in range(12):
            A = JtJ + lam * (np.diag(np.diag(JtJ)) + 1e-12 * np.eye(n))
            try:
                dx = -np.linalg.lstsq(A, g, rcond=None)[0]
            except np.linalg.LinAlgError:
                break
            xn = np.clip(x + dx, lower, upper)
            rn = res(xn)
            fn = float(rn @ rn)
            if fn < f:
                x, r, f = xn, rn, fn
                lam = max(lam / 3, 1e-12)
                improved = True
                break
            lam *= 4
        if not improved:
            break
    return x


def newton_to_zero_set(res, x0, lower, upper, maxiter: int = 25, h: float = 1e-7,
                       tol: float = 1e-28) -> np.ndarray:
    """Minimum-norm Gauss-Newton on ``res(x) -> (C,)`` inside ``[lower, upper]`` from ``x0``.

    Active set: a coordinate on a bound whose step points outwards is frozen and the
    step recomputed on the others; backtracking on ``|res|^2``; stops when the residual
    stalls (less than a halving over 5 iterations).  Returns the last iterate (in the box);
    the caller checks the residual.  (Complements :func:`project_to_zero_set`, whose damped
    steps stall on the underdetermined systems of the radius sweep.)
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    n = len(x)
    r = res(x)
    f = float(r @ r)
    hist = [f]
    for it in range(maxiter):
        if f < tol:
            break
        D = np.empty((len(r), n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            D[:, k] = (res(x + e) - r) / h
        free = np.ones(n, dtype=bool)
        for _ in range(n):
            dx = np.zeros(n)
            if free.any():
                dx[free] = -np.linalg.pinv(D[:, free], rcond=1e-10) @ r
            out = free & (((x <= lower) & (dx < 0)) | ((x >= upper) & (dx > 0)))
            if not out.any():
                break
            free &= ~out
        a, moved = 1.0, False
        while a > 1e-4:
            xn = np.clip(x + a * dx, lower, upper)
            rn = res(xn)
            fn = float(rn @ rn)
            if fn < f:
                x, r, f, moved = xn, rn, fn, True
                break
            a *= 0.5
        if not moved:
            break
        hist.append(f)
        if len(hist) > 5 and f > 0.5 * hist[-6]:
            break
    return x


def bounded_extremum(fun, x0, lower, upper, sign: float = 1.0, maxiter: int = 100,
                     h: float = 1e-7) -> tuple[np.ndarray, float]:
    """Local minimum of ``sign * fun`` in a box by projected gradient descent with backtracking.

    Returns ``(x, fun(x))``.
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    fx = sign * fun(x)
    step = 0.1
    n = len(x)
    for _ in range(maxiter):
        g = np.empty(n)
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            g[k] = (sign * fun(np.clip(x + e, lower, upper + h)) - fx) / h
        moved = False
        while step > 1e-12:
            xn = np.clip(x - step * g, lower, upper)
            fn = sign * fun(xn)
            if fn < fx - 1e-4 * float(g @ (x - xn)) and np.any(xn != x):
                x, fx = xn, fn
                step *= 2
                moved = True
                break
            step *= 0.5
        if not moved:
            break
    return x, sign * fx


def central_gradient(f, x, h: float = 1e-7) -> np.ndarray:
    """Central-difference gradient of a scalar ``f`` at ``x``. Shape (n,)."""
    g = np.empty(len(x))
    for k in range(len(x)):
        e = np.zeros(len(x))
        e[k] = h
        g[k] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def slide_extreme(R, F, q0, sign, lo, hi, iters: int = 60):
    """Move along the zero set of the scalar ``F`` from ``q0`` to a local extremum of the scalar ``R``.

    ``sign`` +1 to increase R, -1 to decrease it.  Projected-gradient steps on R tangent to
    ``F = 0``, each followed by Newton steps back onto ``F = 0``, clipped to ``[lo, hi]``.
    Returns the point (``None`` if no step stayed on the set).
    """
    q = np.array(q0, dtype=float)
    step = 0.05
    moved = False
    for _ in range(iters):
        gR, gF = central_gradient(R, q), central_gradient(F, q)
        nF = float(gF @ gF)
        if nF == 0:
            break
        t = gR - (gR @ gF) / nF * gF
        nt = float(np.linalg.norm(t))
        if nt < 1e-12:
            break
        qn = np.clip(q + sign * step * t / nt, lo, hi)
        for _ in range(10):
            f = F(qn)
            if abs(f) < 1e-14:
                break
            g = central_gradient(F, qn)
            qn = np.clip(qn - f / float(g @ g) * g, lo, hi)
        if abs(F(qn)) < 1e-12 and sign * (R(qn) - R(q)) > 0:
            q, moved = qn, True
            step *= 1.5
        else:
            step *= 0.5
            if step < 1e-10:
                break
    return q if moved else None
