"""Error-state Kalman filter machinery (numpy), and the divergence checks.

The chain's compiled loop (``bench/nav/_chain_loop.py``) does the same algebra per
sample; these functions are the readable reference it is tested against, plus the
checks the chain runs between blocks:

- ``discrete_transition``: Phi = I + F T + (F T)^2 / 2 over one filter step;
- ``propagate``: P <- Phi P Phi^T + Q T;
- ``joseph_update``: x, P after a linear measurement z = H x + v, R, in Joseph form
  P = (I - K H) P (I - K H)^T + K R K^T, which stays symmetric and positive definite
  under rounding where the short form does not;
- ``check_covariance``: raise ``FilterDiverged`` naming the filter, the time and the
  offending state when P is not finite, not symmetric or not positive definite.
"""

from __future__ import annotations

import numpy as np

from bench.nav.errors import FilterDiverged


def discrete_transition(f: np.ndarray, t_s: float) -> np.ndarray:
    """Second-order transition matrix of a constant F over t_s."""
    ft = np.asarray(f, dtype=float) * t_s
    return np.eye(ft.shape[0]) + ft + 0.5 * ft @ ft


def propagate(p: np.ndarray, phi: np.ndarray, q_psd: np.ndarray, t_s: float) -> np.ndarray:
    """Covariance one step ahead with white process noise of diagonal PSD q_psd."""
    pn = phi @ p @ phi.T + np.diag(np.asarray(q_psd, dtype=float) * t_s)
    return 0.5 * (pn + pn.T)


def joseph_update(x: np.ndarray, p: np.ndarray, z: np.ndarray, h: np.ndarray,
                  r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measurement update; returns (x, P, normalised innovations)."""
    h = np.atleast_2d(np.asarray(h, dtype=float))
    r = np.atleast_2d(np.asarray(r, dtype=float))
    nu = np.atleast_1d(z) - h @ x
    s = h @ p @ h.T + r
    k = np.linalg.solve(s, h @ p).T
    a = np.eye(p.shape[0]) - k @ h
    p_new = a @ p @ a.T + k @ r @ k.T
    return x + k @ nu, 0.5 * (p_new + p_new.T), nu / np.sqrt(np.diag(s))


def check_covariance(p: np.ndarray, names: list[str] | tuple[str, ...], filter_name: str,
                     time_s: float) -> None:
    """Raise FilterDiverged unless P is finite, symmetric and positive definite."""
    where = f"the {filter_name} filter at IMU time {time_s:.2f} s"
    if not np.all(np.isfinite(p)):
        bad = int(np.argwhere(~np.isfinite(np.diag(p))).ravel()[0]) \
            if not np.all(np.isfinite(np.diag(p))) else 0
        raise FilterDiverged(f"{where}: covariance is not finite (state {names[bad]})")
    diag = np.diag(p)
    if np.any(diag <= 0.0):
        bad = int(np.argmin(diag))
        raise FilterDiverged(f"{where}: variance of {names[bad]} is {diag[bad]:.3g}, "
                             f"not positive")
    scale = np.sqrt(diag)
    corr = p / np.outer(scale, scale)
    if not np.all(np.abs(corr - corr.T) <= 1e-9 + 1e-5 * np.abs(corr.T)):  # np.allclose's
        raise FilterDiverged(f"{where}: covariance lost its symmetry")
    sym = 0.5 * (corr + corr.T)
    try:  # the usual case, a fraction of an eigendecomposition: sym + 1e-9 I is definite
        np.linalg.cholesky(sym + 1e-9 * np.eye(sym.shape[0]))
        return
    except np.linalg.LinAlgError:
        pass
    w = np.linalg.eigvalsh(sym)
    if w[0] <= -1e-9:
        raise FilterDiverged(f"{where}: covariance is not positive definite "
                             f"(smallest correlation eigenvalue {w[0]:.3g})")
