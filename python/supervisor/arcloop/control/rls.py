"""Recursive least squares with exponential forgetting, for the log-space process model.

    y = phi . theta + noise,     theta = (a, b),  phi = (ln v, 1),  y = ln dh

Each sample's weight decays by ``lam`` per :meth:`Rls.forget` (one call per layer): after n
layers a sample counts ``lam**n``. With a prior (theta0, P0) the estimate is exactly the
minimiser of ``(theta - theta0)' P0^-1 (theta - theta0) lam^N + sum_k lam^(N - n_k) (y_k - phi_k theta)^2``
(:func:`batch_least_squares`, the closed form the tests compare against).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Rls:
    theta: np.ndarray     #: the estimate
    P: np.ndarray         #: its (scaled) covariance
    lam: float = 1.0      #: forgetting factor per forget() (0 < lam <= 1)

    @classmethod
    def start(cls, theta0: np.ndarray, P0: np.ndarray, lam: float) -> "Rls":
        if not 0.0 < lam <= 1.0:
            raise ValueError(f"forgetting factor: expected 0 < lam <= 1, got {lam}")
        return cls(np.asarray(theta0, float).copy(), np.asarray(P0, float).copy(), float(lam))

    def forget(self) -> None:
        """One step of forgetting: every sample so far (and the prior) weighs lam times less."""
        self.P = self.P / self.lam

    def update(self, phi: np.ndarray, y: float) -> None:
        """One sample (unit weight), the standard RLS gain step."""
        phi = np.asarray(phi, float)
        Pphi = self.P @ phi
        k = Pphi / (1.0 + phi @ Pphi)
        self.theta = self.theta + k * (y - phi @ self.theta)
        self.P = self.P - np.outer(k, Pphi)
        self.P = 0.5 * (self.P + self.P.T)

    def update_batch(self, Phi: np.ndarray, y: np.ndarray) -> None:
        """A layer's samples, one by one (no forgetting between them)."""
        for phi, yy in zip(np.asarray(Phi, float), np.asarray(y, float)):
            self.update(phi, float(yy))


def batch_least_squares(theta0: np.ndarray, P0: np.ndarray, lam: float, layers: list[tuple[np.ndarray, np.ndarray]]
                        ) -> np.ndarray:
    """The closed form RLS must equal: layer j of N (each (Phi, y), forget() before each) weighs lam^(N-j)."""
    n = len(layers)
    A = np.linalg.inv(np.asarray(P0, float)) * lam ** n
    rhs = A @ np.asarray(theta0, float)
    for j, (Phi, y) in enumerate(layers):
        w = lam ** (n - 1 - j)
        Phi = np.asarray(Phi, float)
        A = A + w * Phi.T @ Phi
        rhs = rhs + w * Phi.T @ np.asarray(y, float)
    return np.linalg.solve(A, rhs)
