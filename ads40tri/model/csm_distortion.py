"""Lens distortion models of CSM image support data (ISDs), with their inverses, vectorised.

A distortion model maps the *distorted* focal-plane position of a pixel (where the detector is) to the
*undistorted* one (where an ideal pinhole camera would see the same ray), and back. The models and their
coefficient layouts are those of an ISD's ``optical_distortion`` object, as ALE writes them and usgscsm reads
them (``src/Distortion.cpp``), which in turn follow ISIS's camera distortion maps.

Units
-----
The public functions take and return focal-plane coordinates in metres. The coefficients stay as the ISD
gives them: for focal-plane coordinates in millimetres (the unit of NAIF instrument kernels and of every ISD's
focal length and ``focal2pixel`` transforms); the conversion happens inside.

Models (``x, y`` distorted, ``u, v`` undistorted, all in millimetres here)
------------------------------------------------------------------------
``none``
    ``u, v = x, y``.
``radial``, coefficients ``(k0, k1, k2)``
    ``(u, v) = (x, y) (1 - (k0 + k1 r^2 + k2 r^4))`` with ``r^2 = x^2 + y^2`` (explicit from distorted to
    undistorted; the inverse is solved for ``r`` by Newton's method).
``transverse``, coefficients ``x: (a0..a9)``, ``y: (b0..b9)``
    ``x = sum a_i m_i(u, v)``, ``y = sum b_i m_i(u, v)`` with the monomials
    ``m = (1, u, v, u^2, u v, v^2, u^3, u^2 v, u v^2, v^3)`` (explicit from undistorted to distorted, ISIS's
    transverse model; removing it is Newton's method on the 2 x 2 system).
``lrolrocnac``, coefficient ``k``
    The LRO NAC model (ISIS ``LroNarrowAngleDistortionMap``): ``u = x``, ``v = y / (1 + k y^2)``; the
    inverse is the closed-form root ``y = (1 - sqrt(1 - 4 k v^2)) / (2 k v)`` of ``k v y^2 - y + v = 0``;
    beyond ``|v| = 1 / (2 sqrt k)`` (117.5 mm for the NAC, far outside its 17.7 mm half-swath) there is none,
    and ``distort`` returns ``v`` unchanged, as ISIS and usgscsm do for positions far off the image.
``kaguyalism``, coefficients ``(bx, a0..a3, by, b0..b3)``
    Kaguya's TC and MI (ISIS ``KaguyaTcCameraDistortionMap``): ``u = x + sum a_i r^i + bx``,
    ``v = y + sum b_i r^i + by`` with ``r = |(x, y)|`` (explicit from distorted to undistorted; the inverse by
    Newton's method).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

MM_PER_M = 1000.0        # ISD focal-plane coordinates and coefficients are in millimetres
NEWTON_ITERATIONS = 30   # more than enough: every model here converges quadratically within a few steps
NEWTON_TOLERANCE_MM = 1e-14
MONOMIALS = 10           # terms of the transverse model's cubic polynomial in (u, v)

KAGUYA_TERMS = 4        # powers 0..3 of r in each axis of the Kaguya LISM model

MODELS = ("none", "radial", "transverse", "lrolrocnac", "kaguyalism")
COEFFICIENT_COUNTS = {"none": 0, "radial": 3, "transverse": 2 * MONOMIALS, "lrolrocnac": 1,
                      "kaguyalism": 2 * (KAGUYA_TERMS + 1)}


def _newton_2d(value_and_jacobian: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]],
               target_x: np.ndarray, target_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``f(x, y) = (target_x, target_y)`` by Newton steps from the target itself.

    ``value_and_jacobian(x, y)`` returns ``(f_x, f_y, df_x/dx, df_x/dy, df_y/dx, df_y/dy)``; the steps stop when
    every point moved by at most :data:`NEWTON_TOLERANCE_MM` (or after :data:`NEWTON_ITERATIONS`).
    """
    x, y = target_x.copy(), target_y.copy()
    for _ in range(NEWTON_ITERATIONS):
        fx, fy, j11, j12, j21, j22 = value_and_jacobian(x, y)
        rx, ry = target_x - fx, target_y - fy
        det = j11 * j22 - j12 * j21
        dx, dy = (j22 * rx - j12 * ry) / det, (j11 * ry - j21 * rx) / det
        x, y = x + dx, y + dy
        if np.all(np.abs(dx) + np.abs(dy) <= NEWTON_TOLERANCE_MM):
            break
    return x, y


def _monomials(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v, u ** 3, u * u * v, u * v * v, v ** 3], axis=-1)


def _monomial_derivatives(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    zero, one = np.zeros_like(u), np.ones_like(u)
    d_du = np.stack([zero, one, zero, 2 * u, v, zero, 3 * u * u, 2 * u * v, v * v, zero], axis=-1)
    d_dv = np.stack([zero, zero, one, zero, u, 2 * v, zero, u * u, 2 * u * v, 3 * v * v], axis=-1)
    return d_du, d_dv


@dataclass(frozen=True)
class Distortion:
    """A lens distortion model of an ISD.

    Parameters
    ----------
    model : str
        One of :data:`MODELS`.
    coefficients : numpy.ndarray
        The ISD's coefficients, for millimetres: ``(k0, k1, k2)`` (radial), ``(a0..a9, b0..b9)`` (transverse,
        the ``x`` polynomial then the ``y`` one), ``(k,)`` (lrolrocnac), ``(bx, a0..a3, by, b0..b3)``
        (kaguyalism), ``()`` (none).
    """

    model: str
    coefficients: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float).reshape(-1)
        if self.model not in COEFFICIENT_COUNTS:
            raise ValueError(f"unknown distortion model {self.model!r}; known: {', '.join(MODELS)}")
        if c.size != COEFFICIENT_COUNTS[self.model]:
            raise ValueError(f"distortion model {self.model!r} takes {COEFFICIENT_COUNTS[self.model]} coefficients, "
                             f"got {c.size}")
        object.__setattr__(self, "coefficients", c)

    def undistort(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted focal-plane coordinates (m) of distorted ones (m), elementwise."""
        x, y = np.broadcast_arrays(np.asarray(x_m, dtype=float) * MM_PER_M, np.asarray(y_m, dtype=float) * MM_PER_M)
        u, v = getattr(self, f"_undistort_{self.model}")(x, y)
        return u / MM_PER_M, v / MM_PER_M

    def distort(self, u_m: ArrayLike, v_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Distorted focal-plane coordinates (m) of undistorted ones (m): the inverse of :meth:`undistort`."""
        u, v = np.broadcast_arrays(np.asarray(u_m, dtype=float) * MM_PER_M, np.asarray(v_m, dtype=float) * MM_PER_M)
        x, y = getattr(self, f"_distort_{self.model}")(u, v)
        return x / MM_PER_M, y / MM_PER_M

    # --- none
    def _undistort_none(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x.copy(), y.copy()

    _distort_none = _undistort_none

    # --- radial
    def _radial_factor(self, r2: np.ndarray) -> np.ndarray:
        k0, k1, k2 = self.coefficients
        return 1.0 - (k0 + r2 * (k1 + r2 * k2))

    def _undistort_radial(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self._radial_factor(x * x + y * y)
        return x * s, y * s

    def _distort_radial(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k0, k1, k2 = self.coefficients
        rho = np.hypot(u, v)                     # undistorted radius; solve r (1 - k0 - k1 r^2 - k2 r^4) = rho
        r = rho.copy()
        for _ in range(NEWTON_ITERATIONS):
            f = r * self._radial_factor(r * r) - rho
            df = 1.0 - k0 - 3.0 * k1 * r * r - 5.0 * k2 * r ** 4
            step = f / df
            r = r - step
            if np.all(np.abs(step) <= NEWTON_TOLERANCE_MM):
                break
        scale = np.divide(r, rho, out=np.full_like(rho, 1.0 / (1.0 - k0)), where=rho > 0.0)
        return u * scale, v * scale

    # --- transverse
    def _distort_transverse(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = _monomials(u, v)
        return m @ self.coefficients[:MONOMIALS], m @ self.coefficients[MONOMIALS:]

    def _undistort_transverse(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.coefficients[:MONOMIALS], self.coefficients[MONOMIALS:]

        def value_and_jacobian(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
            d_du, d_dv = _monomial_derivatives(u, v)
            return (*self._distort_transverse(u, v), d_du @ a, d_dv @ a, d_du @ b, d_dv @ b)

        return _newton_2d(value_and_jacobian, x, y)

    # --- kaguyalism
    def _kaguya(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        c = self.coefficients
        bx, a, by, b = c[0], c[1:1 + KAGUYA_TERMS], c[1 + KAGUYA_TERMS], c[2 + KAGUYA_TERMS:]
        r = np.hypot(x, y)
        powers = np.stack([r ** i for i in range(KAGUYA_TERMS)], axis=-1)
        slopes = np.stack([i * r ** (i - 1) if i else np.zeros_like(r) for i in range(KAGUYA_TERMS)], axis=-1)
        return x + powers @ a + bx, y + powers @ b + by, slopes @ a, slopes @ b, r

    def _undistort_kaguyalism(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v, *_ = self._kaguya(x, y)
        return u, v

    def _distort_kaguyalism(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        def value_and_jacobian(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
            fu, fv, gx, gy, r = self._kaguya(x, y)
            rs = np.where(r > 0.0, r, 1.0)
            cx, cy = np.where(r > 0.0, x / rs, 0.0), np.where(r > 0.0, y / rs, 0.0)
            return fu, fv, 1.0 + gx * cx, gx * cy, gy * cx, 1.0 + gy * cy

        return _newton_2d(value_and_jacobian, u, v)

    # --- lrolrocnac
    def _undistort_lrolrocnac(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        (k,) = self.coefficients
        return x.copy(), y / (1.0 + k * y * y)

    def _distort_lrolrocnac(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        (k,) = self.coefficients
        disc = 1.0 - 4.0 * k * v * v
        root = 2.0 * v / (1.0 + np.sqrt(np.maximum(disc, 0.0)))   # the root nearest v, without cancellation
        return u.copy(), np.where(disc >= 0.0, root, v)            # no root (|v| > 1 / (2 sqrt k)): far off the image


__all__ = ["COEFFICIENT_COUNTS", "MM_PER_M", "MODELS", "Distortion"]
