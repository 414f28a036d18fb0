"""Clamped-mass assumed modes of a uniform Euler-Bernoulli link (eqns 1-2).

A link of length l, density rho and rigidity EI is clamped at its joint,
phi(0) = phi'(0) = 0, and carries at its tip a mass M and a rotary inertia J:

    EI phi''(l)  =  J w^2 phi'(l),      EI phi'''(l) = -M w^2 phi(l),
    w^2 = beta^4 EI / rho.

The solutions are phi(x) = A (cos bx - cosh bx) + C (sin bx - sinh bx) with b = beta,
and beta solves the 2x2 frequency determinant.  Each mode is normalized so that

    int_0^l rho phi^2 dx + M phi(l)^2 + J phi'(l)^2 = m      (m = rho l),

and signed so that phi''(0) > 0 (the convention of De Luca & Siciliano's transcription);
its modal stiffness is k = w^2 m.  With the paper's data this gives K = diag(38.787,
513.31, 536.09, 20792.7) N/m (section 6 prints 38.79, 513.37, 536.09, 20792.09).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LinkModes", "clamped_mass_modes"]

_N_GAUSS = 48


@dataclass(frozen=True)
class LinkModes:
    """Mode shapes of one link and the modal integrals the dynamics need.

    Attributes (m_i = number of modes)
    ----------
    beta : (m_i,) wave numbers [1/m]
    omega : (m_i,) natural frequencies of the clamped-mass beam [rad/s]
    k : (m_i,) modal stiffness k_ij = omega_ij^2 m [N/m]
    A, C : (m_i,) shape coefficients (see module docstring)
    phi_e, dphi_e : (m_i,) phi(l) [-], phi'(l) [1/m] at the tip
    v : (m_i,) int rho phi dx [kg]
    w : (m_i,) int rho x phi dx [kg m]
    Z : (m_i, m_i) int rho phi phi^T dx [kg]
    """

    length: float
    beta: np.ndarray
    omega: np.ndarray
    k: np.ndarray
    A: np.ndarray
    C: np.ndarray
    phi_e: np.ndarray
    dphi_e: np.ndarray
    v: np.ndarray
    w: np.ndarray
    Z: np.ndarray

    @property
    def freq_hz(self) -> np.ndarray:
        """Natural frequencies [Hz], shape (m_i,)."""
        return self.omega / (2.0 * math.pi)

    def shapes(self, x, derivative: int = 0) -> np.ndarray:
        """Mode shapes or their x-derivatives.

        Parameters
        ----------
        x : float or (N,) array, positions along the link [m], 0 <= x <= l
        derivative : 0, 1, 2 or 3

        Returns
        -------
        (N, m_i) array (N = 1 for a scalar x): d^k phi_j / dx^k at x.
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))[:, None]
        b = self.beta[None, :]
        bx = b * x
        c, s, ch, sh = np.cos(bx), np.sin(bx), np.cosh(bx), np.sinh(bx)
        if derivative == 0:
            f, g = c - ch, s - sh
        elif derivative == 1:
            f, g = -s - sh, c - ch
        elif derivative == 2:
            f, g = -c - ch, -s - sh
        elif derivative == 3:
            f, g = s - sh, -c - ch
        else:
            raise ValueError("derivative must be 0, 1, 2 or 3")
        return b ** derivative * (self.A * f + self.C * g)


def _frequency_matrix(b: float, m_hat: float, j_hat: float) -> np.ndarray:
    """Boundary-condition matrix at the tip in (A, C), rows divided by cosh(b)."""
    c, s = math.cos(b), math.sin(b)
    ch, sh = math.cosh(b), math.sinh(b)
    jb3, mb = j_hat * b ** 3, m_hat * b
    rows = np.array([
        [-c - ch + jb3 * (s + sh), -s - sh - jb3 * (c - ch)],   # moment: EI phi'' = J w^2 phi'
        [s - sh + mb * (c - ch), -c - ch + mb * (s - sh)],      # shear: EI phi''' = -M w^2 phi
    ])
    return rows / ch


def _det(b: float, m_hat: float, j_hat: float) -> float:
    F = _frequency_matrix(b, m_hat, j_hat)
    return F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]


def _det_grid(b: np.ndarray, m_hat: float, j_hat: float) -> np.ndarray:
    """:func:`_det` at every b of an array at once (to bracket the roots; the roots
    themselves are refined on :func:`_det`)."""
    c, s, ch, sh = np.cos(b), np.sin(b), np.cosh(b), np.sinh(b)
    jb3, mb = j_hat * b ** 3, m_hat * b
    F00, F01 = (-c - ch + jb3 * (s + sh)) / ch, (-s - sh - jb3 * (c - ch)) / ch
    F10, F11 = (s - sh + mb * (c - ch)) / ch, (-c - ch + mb * (s - sh)) / ch
    return F00 * F11 - F01 * F10


def clamped_mass_modes(length: float, rho: float, EI: float, tip_mass: float,
                       tip_inertia: float, n_modes: int = 2) -> LinkModes:
    """Compute the first ``n_modes`` clamped-mass modes of a uniform link.

    Parameters
    ----------
    length, rho, EI : link length [m], linear density [kg/m], rigidity [N m^2]
    tip_mass, tip_inertia : M [kg] and J [kg m^2] carried at the tip
    n_modes : number of modes (>= 1)

    Returns
    -------
    LinkModes
    """
    m = rho * length
    m_hat = tip_mass / m
    j_hat = tip_inertia / (rho * length ** 3)
    # Bracket the roots b = beta l of the frequency determinant on a fine grid.
    grid = np.linspace(1e-3, math.pi * (n_modes + 2), 400 * (n_modes + 2))
    vals = _det_grid(grid, m_hat, j_hat)
    from scipy.optimize import brentq   # here: importing flexarm stays light
    roots = []
    for i in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]:
        roots.append(brentq(_det, grid[i], grid[i + 1], args=(m_hat, j_hat),
                            xtol=1e-15, rtol=4 * np.finfo(float).eps))
        if len(roots) == n_modes:
            break
    if len(roots) < n_modes:
        raise RuntimeError(f"found only {len(roots)} of {n_modes} modes")
    bl = np.array(roots)
    beta = bl / length

    # Gauss-Legendre nodes on [0, l] for the modal integrals.
    xg, wg = np.polynomial.legendre.leggauss(_N_GAUSS)
    xq = 0.5 * length * (xg + 1.0)
    wq = 0.5 * length * wg * rho

    A = np.empty(n_modes)
    C = np.empty(n_modes)
    for j, b in enumerate(bl):
        F = _frequency_matrix(b, m_hat, j_hat)
        r = F[0] if abs(F[0]).max() >= abs(F[1]).max() else F[1]
        A[j], C[j] = r[1], -r[0]           # null vector of the singular matrix
    modes = LinkModes(length, beta, np.zeros(n_modes), np.zeros(n_modes), A, C,
                      *(np.zeros(n_modes) for _ in range(4)), np.zeros((n_modes, n_modes)))
    # Sign: phi''(0) = -2 A beta^2 > 0; scale: generalized modal mass = m.
    sign = np.where(A < 0, 1.0, -1.0)
    phi_q = modes.shapes(xq) * sign
    phi_e = modes.shapes(length)[0] * sign
    dphi_e = modes.shapes(length, 1)[0] * sign
    norm = (wq @ phi_q ** 2) + tip_mass * phi_e ** 2 + tip_inertia * dphi_e ** 2
    scale = sign * np.sqrt(m / norm)
    A, C = A * scale, C * scale
    phi_q = phi_q * np.sqrt(m / norm)
    omega = beta ** 2 * math.sqrt(EI / rho)
    return LinkModes(
        length=length, beta=beta, omega=omega, k=omega ** 2 * m, A=A, C=C,
        phi_e=phi_e * np.sqrt(m / norm), dphi_e=dphi_e * np.sqrt(m / norm),
        v=wq @ phi_q, w=(wq * xq) @ phi_q, Z=(phi_q * wq[:, None]).T @ phi_q,
    )
