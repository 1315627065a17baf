"""The interface every bridge model offers to the interaction solver.

Both the orthotropic plate (:mod:`simulator.bridge.plate`) and the Euler-Bernoulli
beam (:mod:`simulator.bridge.beam`) satisfy :class:`BridgeModel`, so the
vehicle-bridge interaction solver never needs to know which one it drives.

Conventions
-----------
- Coordinates: ``x`` longitudinal, supports at ``x = 0`` and ``x = span_m``,
  vehicles travel in ``+x``; ``y`` transverse, ``0 <= y <= width_m``
  (``width_m = 0`` for a beam, whose ``y`` arguments are ignored).
- Displacement ``w`` is **downward positive**, in metres; a downward wheel
  force is positive, so ``f_b = L @ f_v`` with ``L = displacement_rows(x, y).T``
  (equations 3-4 of the paper).
- Strain is the longitudinal strain at a fibre ``c`` below the neutral axis,
  dimensionless, **tension positive**: ``eps = -c * d2w/dx2`` with ``w`` downward
  (a sagging span has its largest downward ``w`` inside the span, so
  ``d2w/dx2 < 0`` there, and the bottom face is stretched: ``eps > 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse


@dataclass(frozen=True)
class ModalBasis:
    """Lowest modes of a bridge model.

    Attributes
    ----------
    frequencies_hz : ndarray, shape (n_modes,)
        Undamped natural frequencies, ascending, Hz.
    shapes : ndarray, shape (n_dof, n_modes)
        Mode shapes, mass-normalised: ``shapes.T @ M @ shapes = I``.
    damping_ratios : ndarray, shape (n_modes,)
        Rayleigh damping ratio per mode,
        ``zeta_i = alpha / (2 omega_i) + beta omega_i / 2``, dimensionless.
    """

    frequencies_hz: np.ndarray
    shapes: np.ndarray
    damping_ratios: np.ndarray

    @property
    def n_modes(self) -> int:
        """Number of modes held."""
        return int(self.frequencies_hz.shape[0])

    @property
    def omegas_rad_s(self) -> np.ndarray:
        """Circular natural frequencies, shape (n_modes,), rad/s."""
        return 2.0 * np.pi * self.frequencies_hz


@runtime_checkable
class BridgeModel(Protocol):
    """What the interaction solver needs from a bridge.

    Attributes
    ----------
    span_m : float
        Distance between the supports at ``x = 0`` and ``x = span_m``, m.
    width_m : float
        Deck width, m; 0 for a beam.
    n_dof : int
        Number of free degrees of freedom.
    K, M : scipy.sparse.csr_matrix, shape (n_dof, n_dof)
        Stiffness (N/m and consistent units) and mass (kg) over the free DOFs.
    rayleigh_alpha, rayleigh_beta : float
        Damping ``C = rayleigh_alpha * M + rayleigh_beta * K`` (1/s and s).
    """

    span_m: float
    width_m: float
    n_dof: int
    K: scipy.sparse.csr_matrix
    M: scipy.sparse.csr_matrix
    rayleigh_alpha: float
    rayleigh_beta: float

    def displacement_rows(self, x_m: np.ndarray, y_m: np.ndarray) -> scipy.sparse.csr_matrix:
        """Interpolation rows for the deflection at points.

        Parameters
        ----------
        x_m, y_m : ndarray, shape (n_points,)
            Point coordinates, m. Points with ``x`` outside ``[0, span_m]`` get an
            all-zero row (a wheel off the bridge).

        Returns
        -------
        csr_matrix, shape (n_points, n_dof)
            ``rows @ u`` is the downward deflection (m) at the points; the transpose
            is the load location matrix ``L`` of equations 3-4.
        """
        ...

    def strain_rows(
        self, x_m: np.ndarray, y_m: np.ndarray, depth_below_neutral_axis_m: float = 0.5
    ) -> scipy.sparse.csr_matrix:
        """Rows giving the longitudinal strain at points below the neutral axis.

        Parameters
        ----------
        x_m, y_m : ndarray, shape (n_points,)
            Gauge coordinates, m.
        depth_below_neutral_axis_m : float
            Distance ``c`` of the gauge below the neutral axis, m.

        Returns
        -------
        csr_matrix, shape (n_points, n_dof)
            ``rows @ u`` is the strain (dimensionless, tension positive).
        """
        ...

    def modes(self, n_modes: int) -> ModalBasis:
        """Lowest ``n_modes`` modes, mass-normalised, with Rayleigh damping ratios."""
        ...

    def static_deflection(self, loads: np.ndarray) -> np.ndarray:
        """Solve ``K u = loads`` (cached sparse LU).

        Parameters
        ----------
        loads : ndarray, shape (n_dof,) or (n_dof, n_cases)
            Nodal loads, N (downward positive).

        Returns
        -------
        ndarray, same shape as ``loads``
            Displacements ``u``, m.
        """
        ...
