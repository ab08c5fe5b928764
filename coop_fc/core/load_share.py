"""Static load shares w_i: how much of the load's mass each agent carries.

At the level hanging equilibrium with vertical cables, the cable tensions w_i g balance the load's
weight and its moments about the centre of mass:

    Σ w_i = m_l,   Σ w_i r_i,x = 0,   Σ w_i r_i,y = 0,   w_i ≥ 0

with r_i the anchor points in the load frame relative to the centre of mass (only x, y matter:
the geometry is taken in projection on the horizontal plane). Two anchors: the lever rule along
the bar. Three non-collinear anchors: the unique solution. More: the minimum-norm non-negative
solution (the most even split that balances). A centre of mass outside the anchors' convex hull
cannot be balanced by pulling cables and is rejected. This runs at configuration time, so it may
use numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coop_fc.core.vec import Vec3

_TOL_M = 1e-9


class LoadShareError(ValueError):
    """The anchor geometry cannot carry the load with cables in tension."""


def load_shares(anchors_m: Sequence[Vec3], load_mass_kg: float) -> tuple[float, ...]:
    """Load mass carried by each anchor, kg, in the order of `anchors_m`.

    anchors_m: anchor points in the load frame relative to the load's centre of mass, m (z is
    ignored). Raises LoadShareError when the centre of mass is outside the anchors' hull.
    """
    if not load_mass_kg >= 0.0 or not math.isfinite(load_mass_kg):
        raise ValueError(f"load mass must be finite and >= 0, got {load_mass_kg}")
    if not anchors_m:
        raise LoadShareError("no anchors given")
    xy = np.array([[float(a[0]), float(a[1])] for a in anchors_m])
    if not np.all(np.isfinite(xy)):
        raise ValueError(f"anchor coordinates must be finite: {list(anchors_m)}")
    scale = max(1.0, float(np.max(np.abs(xy))))
    tol = _TOL_M * scale
    _check_com_inside_hull(xy, tol)
    if len(xy) == 1:
        return (load_mass_kg,)
    if len(xy) == 2:
        return _lever_rule(xy, load_mass_kg)
    return _min_norm_nonnegative(xy, load_mass_kg, tol)


def _lever_rule(xy: np.ndarray, m: float) -> tuple[float, float]:
    d = xy[1] - xy[0]
    length2 = float(d @ d)
    # Position of the centre of mass (the origin) along the bar from anchor 0, as a fraction.
    s = float(-xy[0] @ d) / length2
    return (m * (1.0 - s), m * s)


def _min_norm_nonnegative(xy: np.ndarray, m: float, tol: float) -> tuple[float, ...]:
    """min ½‖w‖² s.t. A w = b, w ≥ 0, solved through its dual: w = max(0, Aᵀλ).

    The dual θ(λ) = bᵀλ − ½‖max(0, Aᵀλ)‖² is concave and piecewise quadratic in 3 unknowns; a
    damped semismooth Newton ascent finds the active set, then the solution is polished exactly
    on that set.
    """
    n = len(xy)
    A = np.vstack([np.ones(n), xy[:, 0], xy[:, 1]])
    b = np.array([m, 0.0, 0.0])

    def dual(lam: np.ndarray) -> float:
        w = np.maximum(0.0, A.T @ lam)
        return float(b @ lam - 0.5 * (w @ w))

    lam = np.linalg.lstsq(A @ A.T, b, rcond=None)[0]
    for _ in range(200):
        w = np.maximum(0.0, A.T @ lam)
        grad = b - A @ w
        if float(np.linalg.norm(grad)) <= 1e-12 * max(1.0, m):
            break
        active = (A.T @ lam) > 0.0
        H = A[:, active] @ A[:, active].T + 1e-12 * np.eye(3)
        step = np.linalg.lstsq(H, grad, rcond=None)[0]
        t, base, slope = 1.0, dual(lam), float(grad @ step)
        while dual(lam + t * step) < base + 1e-4 * t * slope and t > 1e-12:
            t *= 0.5
        lam = lam + t * step
    support = (A.T @ lam) > tol * max(1.0, m)
    As = A[:, support]
    ws = As.T @ np.linalg.lstsq(As @ As.T, b, rcond=None)[0]
    w = np.zeros(n)
    w[support] = np.maximum(0.0, ws)
    residual = float(np.linalg.norm(A @ w - b))
    if residual > 1e-6 * max(1.0, m):
        raise LoadShareError(f"could not balance the load (residual {residual:.3g})")
    return tuple(float(v) for v in w)


def _check_com_inside_hull(xy: np.ndarray, tol: float) -> None:
    """Raise LoadShareError unless the origin lies in the convex hull of the points."""
    listing = ", ".join(f"({x:g}, {y:g})" for x, y in xy)
    hull = _convex_hull(xy, tol)
    if len(hull) == 1:
        if float(np.linalg.norm(hull[0])) > tol:
            raise LoadShareError(
                f"the load's centre of mass is not under its single anchor {listing} m"
            )
        return
    if len(hull) == 2:
        p, q = hull
        d = q - p
        s = float(-p @ d) / float(d @ d)
        off_line = abs(float(p[0] * d[1] - p[1] * d[0])) / float(np.linalg.norm(d))
        if off_line > tol or s < -tol or s > 1.0 + tol:
            raise LoadShareError(
                "the load's centre of mass is not on the segment between the anchors "
                f"{listing} m (in projection on the horizontal plane): the cables cannot "
                "balance its weight"
            )
        return
    for i in range(len(hull)):
        p, q = hull[i], hull[(i + 1) % len(hull)]
        d = q - p
        # Counter-clockwise hull: the origin must be on the left of every edge.
        cross = float(d[0] * (-p[1]) - d[1] * (-p[0])) / float(np.linalg.norm(d))
        if cross < -tol:
            raise LoadShareError(
                f"the load's centre of mass is outside the convex hull of the anchors {listing} m "
                f"(by {-cross:.3g} m): the cables cannot balance its weight"
            )


def _convex_hull(xy: np.ndarray, tol: float) -> list[np.ndarray]:
    """Counter-clockwise convex hull (monotone chain); collinear points are dropped."""
    pts = sorted({(float(x), float(y)) for x, y in xy})
    if len(pts) <= 2:
        merged = [np.array(p) for p in pts]
        if len(merged) == 2 and float(np.linalg.norm(merged[1] - merged[0])) <= tol:
            return merged[:1]
        return merged

    def turn(o: tuple[float, float], a: tuple[float, float], c: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (c[1] - o[1]) - (a[1] - o[1]) * (c[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= tol * tol:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= tol * tol:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    return [np.array(p) for p in hull]
