"""LQR gain design for the chains of integrators of chapters 3 and 4 (design time, numpy/scipy).

K = R⁻¹ Bᵀ P with P the stabilising solution of the continuous algebraic Riccati equation
AᵀP + PA − PBR⁻¹BᵀP + Q = 0, for the control u = −K x.

- Chapter 3 (3.50)–(3.52): the 4-integrator chain (x, ẋ, ẍ, x⁽³⁾), Q = diag(1, 1, 0.1, 0.01),
  R = 1 gives K = [1, 2.91712925, 3.75482154, 2.74219676], used for K_tra = K_alt.
- Chapter 4 (4.48)–(4.50): the double integrator p̈ = u, Q = diag(10, 1), R = 1 gives
  K = [3.16227766, 2.70639157] = [√10, √(1 + 2√10)]. The first entry multiplies the position:
  it is the objective gain k_p = 3.162 N/m, and the second the damping k_v = 2.706 N·s/m. The
  thesis' (4.48) prints these labels the other way round.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from coop_fc.extras import needs


def integrator_chain(order: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x⁽order⁾ = u with state (x, ẋ, …, x⁽order−1⁾), the form (3.27)."""
    if order < 1:
        raise ValueError(f"integrator chain order must be >= 1, got {order}")
    A = np.diag(np.ones(order - 1), k=1)
    B = np.zeros((order, 1))
    B[-1, 0] = 1.0
    return A, B


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Continuous-time LQR gain K (shape m × n) for ẋ = Ax + Bu, u = −Kx."""
    with needs("sim"):
        from scipy import linalg  # type: ignore[import-untyped]

    P = linalg.solve_continuous_are(A, B, Q, R)
    K: np.ndarray = np.linalg.solve(R, B.T @ P)
    closed = np.linalg.eigvals(A - B @ K)
    if not np.all(closed.real < 0.0):
        raise ValueError(f"LQR design is not stabilising (closed-loop eigenvalues {closed})")
    return K


def chain_lqr_gain(q_diagonal: Sequence[float], r: float = 1.0) -> tuple[float, ...]:
    """LQR gain of the integrator chain whose order is len(q_diagonal), as a float tuple."""
    A, B = integrator_chain(len(q_diagonal))
    K = lqr_gain(A, B, np.diag(np.asarray(q_diagonal, dtype=float)), np.array([[float(r)]]))
    return tuple(float(k) for k in K[0])
