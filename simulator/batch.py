"""Many crossings at once: the modal VBI solver of :mod:`simulator.vbi`, batched in numpy.

Same physics, step for step, as :func:`simulator.vbi.simulate_crossing` with a
:class:`~simulator.vbi.ModalSolver`: the vehicle starts ``approach_m`` before the
bridge in static equilibrium on its road, the uncoupled iteration runs until two
successive deflections under the wheels differ by at most
``max(tolerance max|w|, floor_m)`` (tested per crossing: a crossing that has
converged leaves the batch, so every crossing gets exactly the iterations the
single solver would give it), Newmark average acceleration for the vehicle and,
per bridge mode, as an exact IIR filter, and the static correction at the gauges.

What is shared, and why that is exact
-------------------------------------
A *group* is the crossings with one speed, one lateral position and one wheel
layout (a vehicle class): they share the time grid, the wheel positions and so the
mode shapes and static-correction rows under the wheels (the expensive sparse
part of a crossing), computed once per group. A *chunk* (up to ``batch_size``
crossings) lies in one group and holds one vehicle (payload variants of a class are
distinct vehicles: same wheel layout, own masses and loads; each one's diagonalised
Newmark recurrence is cached on it); every crossing has its own road profile. The
road elevation under the wheels is evaluated once per road and speed (it does not
depend on the lateral position). Speeds and lateral positions are therefore best
drawn from a grid (a study's speeds ``k * 0.1 m/s``, lane positions ``k * 0.05 m``);
a continuous draw makes every crossing its own group: still correct, only the
batching is lost.

How a chunk of ``K`` crossings runs (arrays step-major: step, crossing, channel)
-------------------------------------------------------------------------------
- Vehicle on its road: the approach (5000 steps at 20 m/s) only sets the state at
  the bridge, so it is one matrix product with cached decay kernels
  ``lam^(first-1-j)`` (closed form of the recursion, :func:`vehicle_forces_batch`);
  over the bridge the recursion runs step by step on all ``K x m`` eigen-coordinates
  at once, in cache-sized blocks, with one GEMM per block for the drive and one for
  the wheel forces.
- Bridge: modal forces ``sum_w phi_w F_w`` and the deflection under the wheels are
  batched matrix products per step; the Newmark modal IIR is the single solver's
  ``lfilter`` per mode over all ``K`` crossings; the free-vibration tail is its closed
  form at the output samples (:func:`_free_vibration`).
- The uncoupled iteration is tested per crossing; the vehicle correction runs only
  for the crossings still iterating (at 20 m/s the paper truck converges in 2).

Output is only what the analysis needs: strain at the gauges (microstrain) at the
passage sampling rate ``1 / (downsample dt)``, i.e. the samples
``strain[:, ::downsample]`` of the single solver's record, including its lead
(zeros: the bridge at rest) and its free-vibration tail (the modal filters run on
with no load). The static correction is evaluated at the output samples only.
Deflections and wheel forces are not returned (``min_wheel_force_n`` reports lift-off
over the crossing itself). ``reduce=`` reduces each crossing where it is computed (in
the worker with ``processes > 1``), e.g. to its DAFs; :func:`simulator.output.strain_passage_document`
turns a result into the ingestion JSON.

Agreement with the single solver: ``tests/simulator/test_batch.py`` asserts 1e-9 of the
peak with the same iteration counts; measured 1.5e-13 (``bench/bench_crossings.py``).
Speed (paper truck, 20 m/s, 4000 crossings, 2 shared cores at load 6-10): 2.2-2.8 ms
CPU per crossing against 13-17 ms for the single solver in the same run.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np
import scipy.signal

from simulator.vbi import (
    _PAD_STEPS,
    CONVERGENCE_FLOOR_M,
    CONVERGENCE_TOLERANCE,
    DEFAULT_APPROACH_M,
    DEFAULT_DT_S,
    DEFAULT_LANE_CENTRE_Y_M,
    MAX_ITERATIONS,
    ConvergenceError,
    CrossingGrid,
    ModalSolver,
    _per_wheel,
    _road_elevation,
    _wheel_rows,
    crossing_grid,
    wheel_positions,
)

DEFAULT_BATCH_SIZE = 32
"""Crossings integrated together (32-64 measured alike); about 1 MB of work arrays per crossing."""


@dataclass(frozen=True)
class Crossing:
    """The inputs of one crossing.

    Attributes
    ----------
    vehicle : simulator.vehicles.base.Vehicle
        The vehicle; crossings of one group must share its wheel layout.
    speed_m_s : float
        Speed, m/s.
    lane_centre_y_m : float
        Transverse position of the vehicle centre line, m.
    road : object with ``elevation_at(x_m)``, optional
        Road profile in bridge coordinates; None = smooth.
    """

    vehicle: Any
    speed_m_s: float
    lane_centre_y_m: float = DEFAULT_LANE_CENTRE_Y_M
    road: Any = None


@dataclass(frozen=True)
class CrossingStrain:
    """Strain of one crossing at the gauges, at the output rate.

    Attributes
    ----------
    speed_m_s : float
        Speed, m/s.
    sampling_rate_hz : float
        ``1 / (downsample * dt_s)``, Hz.
    strain_microstrain : ndarray, shape (n_sensors, n_samples)
        Tension +; equals ``simulate_crossing(...).strain_microstrain[:, ::downsample]``.
    iterations : int
        Bridge solutions of the uncoupled iteration.
    convergence_history : tuple of float
        As :attr:`simulator.vbi.CrossingResult.convergence_history`.
    min_wheel_force_n : float
        Smallest wheel force while the vehicle is on the bridge, N (< 0: lift-off).
    n_lead, n_tail : int
        Output samples before the entry and after the last axle left.
    """

    speed_m_s: float
    sampling_rate_hz: float
    strain_microstrain: np.ndarray
    iterations: int
    convergence_history: tuple[float, ...]
    min_wheel_force_n: float
    n_lead: int
    n_tail: int

    @property
    def wheel_lift_off(self) -> bool:
        return self.min_wheel_force_n < 0.0


# --------------------------------------------------------------------------- vehicle, batched
_SUMMARY_MIN_STEPS = 64  # below this many leading steps the recursion simply runs through them
_BLOCK_VALUES = 32_768  # complex eigen-coordinates per block of steps (~0.5 MB): stays in cache
_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _powers(base: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """``base[None, :] ** exponents[:, None]`` for complex ``base`` (no zero) and integer exponents.

    As ``exp(k log base)``: five times faster than complex integer powers and within 1e-14 of
    them relative to the largest (the tests compare with the step-by-step recursions at 1e-10
    to 1e-12). These powers are most of a fresh vehicle's cost in a study, whose every payload
    and speed is its own vehicle and group.
    """
    return np.exp(np.asarray(exponents, dtype=float)[:, None] * np.log(base.astype(complex))[None, :])


def _approach_kernel(vehicle: Any, dt_s: float, first: int, rate: bool) -> np.ndarray:
    """Weights ``k[j]`` with ``sum_j k[j] z[j] = sum_(j<first) lam^(first-1-j) y[j]``, ``y = z`` or ``z'``.

    ``z'`` is ``numpy.gradient`` of ``z`` (second order, one-sided at the start, central
    inside), so its weighted sum is one over ``z[0 .. first]`` (the record must go on
    after ``first``). Shape (2 m, first + 1): real parts, then imaginary
    parts. Cached per vehicle, ``dt_s`` and ``first``.
    """
    cache = _KERNELS.setdefault(vehicle, {})
    key = (float(dt_s), int(first), bool(rate))
    if key not in cache:
        lam = vehicle._discrete_system(dt_s).eigenvalues
        # The value and rate kernels share their powers (half the cost of a fresh vehicle's).
        power_key = (float(dt_s), int(first), "powers")
        if power_key not in cache:
            cache[power_key] = _powers(lam, np.arange(first - 1, -1, -1)).T  # (m, first)
        powers = cache.pop(power_key) if (float(dt_s), int(first), not rate) in cache else cache[power_key]
        weights = np.zeros((lam.size, first + 1), dtype=complex)
        if not rate:
            weights[:, :first] = powers
        else:
            h = 2.0 * dt_s
            # z'[0] = (-3 z0 + 4 z1 - z2) / (2 dt); z'[j] = (z[j+1] - z[j-1]) / (2 dt), 0 < j < first.
            weights[:, 0] += -3.0 * powers[:, 0] / h
            weights[:, 1] += 4.0 * powers[:, 0] / h
            weights[:, 2] += -1.0 * powers[:, 0] / h
            weights[:, 2 : first + 1] += powers[:, 1:first] / h
            weights[:, 0 : first - 1] -= powers[:, 1:first] / h
        cache[key] = np.concatenate([weights.real, weights.imag])
    return cache[key]


def _pole_scan(lam: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``p[0] = x[0]``, ``p[n] = lam p[n-1] + x[n]``, in place, for every batch row and eigen-coordinate.

    ``x`` : complex, shape (n_steps, K, m), step-major, so that every step is one
    contiguous slice; ``lam`` : complex, shape (m,). A Python loop over the steps with
    one vectorised update of all ``K m`` coordinates each: at these sizes faster than
    one ``lfilter`` per coordinate (which cannot share a call across coefficients).
    """
    tmp = np.empty(x.shape[1:], dtype=x.dtype)
    for j in range(1, x.shape[0]):
        np.multiply(lam, x[j - 1], out=tmp)
        x[j] += tmp
    return x


def vehicle_forces_batch(
    vehicle: Any,
    contact_elevation_m: np.ndarray,
    dt_s: float,
    first: int = 0,
    wheel_source: np.ndarray | None = None,
) -> np.ndarray:
    """Wheel forces of one vehicle for many contact-elevation histories, from rest.

    The diagonalised Newmark recurrence of :meth:`simulator.vehicles.base.Vehicle.response`
    (``q[n+1] = lam q[n] + D0 u[n] + D1 u[n+1]``, ``u = [z; z']``, ``q[0] = 0``) over a
    batch axis, in the shifted coordinate ``p = q - D1 u`` for which it is first order
    in one input, ``p[n+1] = lam p[n] + (lam D1 + D0) u[n]``. The steps before
    ``first`` (the approach) matter only through the state they leave, so for them the
    recursion is replaced by its closed form, one matrix product over the batch::

        p[first] = lam^first p[0] + sum_j lam^(first-1-j) (lam D1 + D0) u[j]

    and from ``first`` on it runs step by step (:func:`_pole_scan`). Arrays are
    step-major (step, crossing, channel): every product is one GEMM. Equal to
    :meth:`Vehicle.wheel_forces` to round-off (sums are ordered differently).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle.
    contact_elevation_m : ndarray, shape (K, n_sources, n_steps)
        Road height minus bridge deflection, m, zero at step 0, per *source*: one row
        per wheel, or fewer rows shared by several wheels (``wheel_source``).
    dt_s : float
        Time step, s.
    first : int
        Return the forces from this step on.
    wheel_source : ndarray of int, shape (n_wheels,), optional
        Row of ``contact_elevation_m`` under every wheel (default: row = wheel). Wheels of
        one axle on a road profile share a row: half the work.

    Returns
    -------
    ndarray, shape (K, n_wheels, n_steps - first)
        Wheel forces on the surface, downward +, N.
    """
    z_src = np.asarray(contact_elevation_m, dtype=float)
    z = np.ascontiguousarray(z_src.transpose(2, 0, 1))  # (n_steps, K, n_src)
    return np.ascontiguousarray(
        _vehicle_forces_steps(vehicle, z, dt_s, first, wheel_source).transpose(1, 2, 0)
    )


def _vehicle_forces_steps(
    vehicle: Any, z: np.ndarray, dt_s: float, first: int = 0, wheel_source: np.ndarray | None = None
) -> np.ndarray:
    """:func:`vehicle_forces_batch` step-major: ``z`` (n_steps, K, n_sources) -> (n_steps - first, K, n_wheels)."""
    n_steps, n_batch, n_src = z.shape
    source = np.arange(vehicle.n_wheels) if wheel_source is None else np.asarray(wheel_source)
    if vehicle.n_dof == 0:
        shape = (n_steps - first, n_batch, vehicle.n_wheels)
        return np.broadcast_to(vehicle.static_wheel_load_n, shape).copy()
    system = vehicle._discrete_system(dt_s)
    if not system.well_conditioned or n_steps < 3:  # the vehicle's own fallback, one by one
        per_crossing = [vehicle.wheel_forces(z[:, k, source].T, dt_s)[:, first:] for k in range(n_batch)]
        return np.ascontiguousarray(np.stack(per_crossing).transpose(2, 0, 1))
    ops = _vehicle_operators(vehicle, dt_s, source, n_src)
    lam, m, n_wheels = ops["lam"], ops["lam"].size, vehicle.n_wheels

    summary = first >= _SUMMARY_MIN_STEPS and n_steps > first + 1
    start = first if summary else 0
    # u = [z, z'] from ``start`` on, z' as numpy.gradient over the whole record (a central
    # difference at ``start``, from the step before).
    n_win = n_steps - start
    u = np.empty((n_win, n_batch, 2 * n_src))
    u[:, :, :n_src] = z[start:]
    if start == 0:
        _gradient_into(z, dt_s, u[:, :, n_src:])
    else:
        _gradient_into(z[start - 1 :], dt_s, u[:, :, n_src:], skip_first=True)
    rate_0 = (-3.0 * z[0] + 4.0 * z[1] - z[2]) / (2.0 * dt_s)  # (K, n_src)
    p_start = -(z[0] @ ops["D1"][:, :n_src].T + rate_0 @ ops["D1"][:, n_src:].T)  # (K, m): q[0] = 0
    if summary:
        history = z[: first + 1].reshape(first + 1, -1)  # (first + 1, K n_src)
        p_start = p_start * lam**first
        for columns, rate in ((slice(0, n_src), False), (slice(n_src, None), True)):
            summed = _approach_kernel(vehicle, dt_s, first, rate) @ history  # (2m, K n_src)
            g = (summed[:m] + 1j * summed[m:]).reshape(m, n_batch, n_src)
            p_start += np.einsum("ic,ikc->ki", ops["E"][:, columns], g)
    # From ``start`` on, in blocks of steps small enough to stay in cache: drive
    # e[n] = E u[n] (a real GEMM on interleaved [Re, Im] columns, viewed as complex), the
    # recursion p[n+1] = lam p[n] + e[n], and forces = P + kt z + ct z' - readout (p + D1 u).
    n_out = n_steps - first
    forces = np.empty((n_out, n_batch, n_wheels))
    p_prev = p_start  # p at the step before the block (at ``start`` for the first block)
    block = max(8, _BLOCK_VALUES // max(1, n_batch * m))
    for b0 in range(0, n_win, block):
        b1 = min(n_win, b0 + block)
        p = np.empty((b1 - b0, n_batch, m), dtype=complex)
        if b0 == 0:
            p[0] = p_start
            lo = 1
        else:
            lo = 0
        # p[b0 + i] = lam p[b0 + i - 1] + e[b0 + i - 1]
        e_rows = u[b0 + lo - 1 : b1 - 1].reshape(-1, 2 * n_src) @ ops["E_ri_T"]
        p[lo:] = e_rows.view(complex).reshape(b1 - b0 - lo, n_batch, m)
        if lo == 0:
            p[0] += lam * p_prev
        _pole_scan(lam, p)
        p_prev = p[-1]
        # Output steps of this block (from ``first`` on).
        k0 = max(b0, first - start)
        if k0 >= b1:
            continue
        rows = slice(k0 - b0, b1 - b0)
        n_rows = b1 - k0
        u_rows = u[k0:b1].reshape(-1, 2 * n_src)
        out = u_rows @ ops["tyre_minus_d1_T"]
        out -= p[rows].view(float).reshape(n_rows * n_batch, 2 * m) @ ops["readout_T"]
        forces[k0 - (first - start) : b1 - (first - start)] = out.reshape(n_rows, n_batch, n_wheels)
    forces += vehicle.static_wheel_load_n
    return forces


def _gradient_into(f: np.ndarray, dx: float, out: np.ndarray, skip_first: bool = False) -> None:
    """``numpy.gradient(f, dx, axis=0, edge_order=2)`` written into ``out`` (without its first row
    if ``skip_first``): the same formulas, without the temporaries."""
    n = f.shape[0]
    offset = 1 if skip_first else 0
    interior = out[1 - offset : n - 1 - offset]
    np.subtract(f[2:], f[:-2], out=interior)
    interior /= 2.0 * dx
    if not skip_first:
        out[0] = (-1.5 / dx) * f[0] + (2.0 / dx) * f[1] + (-0.5 / dx) * f[2]
    out[n - 1 - offset] = (0.5 / dx) * f[n - 3] + (-2.0 / dx) * f[n - 2] + (1.5 / dx) * f[n - 1]


_OPERATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _vehicle_operators(vehicle: Any, dt_s: float, source: np.ndarray, n_src: int) -> dict:
    """Matrices of :func:`vehicle_forces_batch` for one vehicle, step and wheel-to-source map (cached)."""
    cache = _OPERATORS.setdefault(vehicle, {})
    key = (float(dt_s), source.tobytes(), n_src)
    if key in cache:
        return cache[key]
    system = vehicle._discrete_system(dt_s)
    n_wheels, m = vehicle.n_wheels, system.eigenvalues.size
    lam = system.eigenvalues
    d = system.drive01
    # Fold the wheels onto their sources: u_src = [z_src, z_src'] (2 n_src channels).
    fold = np.zeros((2 * n_wheels, 2 * n_src))
    fold[np.arange(n_wheels), source] = 1.0
    fold[n_wheels + np.arange(n_wheels), n_src + source] = 1.0
    D0 = (d[:m] + 1j * d[m : 2 * m]) @ fold  # (m, 2 n_src)
    D1 = (d[2 * m : 3 * m] + 1j * d[3 * m :]) @ fold
    E = lam[:, None] * D1 + D0
    E_ri = np.stack([E.real, E.imag], axis=1).reshape(2 * m, -1)  # rows Re E_0, Im E_0, Re E_1, ...
    # readout_ri acts on [Re q; Im q]; interleave its columns like p.
    r = system.readout_ri
    readout = np.stack([r[:, :m], r[:, m:]], axis=2).reshape(n_wheels, 2 * m)
    readout_d1 = r[:, :m] @ D1.real + r[:, m:] @ D1.imag  # (n_wheels, 2 n_src): readout of D1 u
    has_dof = vehicle.wheel_dof >= 0
    tyre = np.zeros((n_wheels, 2 * n_src))
    tyre[np.arange(n_wheels), source] = vehicle.tyre_stiffness_n_m * has_dof
    tyre[np.arange(n_wheels), n_src + source] = vehicle.tyre_damping_ns_m * has_dof
    cache[key] = {
        "lam": lam,
        "D1": D1,
        "E": E,
        "E_ri_T": np.ascontiguousarray(E_ri.T),
        "readout_T": np.ascontiguousarray(readout.T),
        "tyre_minus_d1_T": np.ascontiguousarray((tyre - readout_d1).T),
    }
    return cache[key]


# --------------------------------------------------------------------------- bridge modes, batched
def _mode_filter(
    b0: np.ndarray, a1: np.ndarray, a2: np.ndarray, force: np.ndarray, previous: tuple | None = None
) -> np.ndarray:
    """The Newmark modal IIR of :func:`simulator.vbi.newmark_sdof_filter` over a batch, step-major.

    ``q[n] = b0 (p[n] + 2 p[n-1] + p[n-2]) - a1 q[n-1] - a2 q[n-2]`` per mode (coefficient
    vectors of shape (m,)), for ``force`` ``p`` of shape (n, K, m), from rest or, with
    ``previous = (p[-2:], q[-2:])`` of a preceding stretch, continuing it. A Python loop
    over the steps with vectorised updates of all ``K m`` coordinates: the time series
    of one mode are not contiguous here, and one ``lfilter`` call per mode on strided
    data was slower.
    """
    n = force.shape[0]
    p_before = np.zeros((2,) + force.shape[1:]) if previous is None else previous[0]
    q_before = np.zeros((2,) + force.shape[1:]) if previous is None else previous[1]
    padded = np.concatenate([p_before, force])
    q = padded[2:] + 2.0 * padded[1:-1] + padded[:-2]
    q *= b0
    tmp = np.empty(force.shape[1:])
    history = [q_before[0], q_before[1]]  # q[n-2], q[n-1]
    for j in range(n):
        row = q[j]
        np.multiply(a1, history[1], out=tmp)
        row -= tmp
        np.multiply(a2, history[0], out=tmp)
        row -= tmp
        history = [history[1], row]
    return q


def _free_vibration(
    b0: np.ndarray, a1: np.ndarray, a2: np.ndarray, p_last: np.ndarray, q_last: np.ndarray, k: np.ndarray
) -> np.ndarray:
    """Modal coordinates at steps ``k`` (>= 0) after the load stopped, shape (len(k), K, m).

    The filter of :func:`_mode_filter` continued with no input: its first two steps
    still carry the last forces ``p_last`` (its FIR part), after which
    ``q[n] = -a1 q[n-1] - a2 q[n-2]`` is homogeneous, with the closed form
    ``c1 mu1^k + c2 mu2^k`` (``mu`` the roots of ``z^2 + a1 z + a2``; for an
    underdamped mode ``c2 mu2^k`` is the conjugate of ``c1 mu1^k``): only the output
    samples are evaluated. Critically damped modes (a double root) fall back to the
    step-by-step filter.
    """
    head = _mode_filter(b0, a1, a2, np.zeros((2,) + p_last.shape[1:]), (p_last, q_last))
    root = np.sqrt((a1 * a1 - 4.0 * a2).astype(complex))
    mu1, mu2 = 0.5 * (-a1 + root), 0.5 * (-a1 - root)
    if np.any(np.abs(mu1 - mu2) < 1e-9):
        zeros = np.zeros((int(k.max()) + 1,) + p_last.shape[1:])
        return _mode_filter(b0, a1, a2, zeros, (p_last, q_last))[k]
    q0, q1 = head[0], head[1]  # (K, m)
    c1 = (q1 - mu2 * q0) / (mu1 - mu2)
    c2 = (mu1 * q0 - q1) / (mu1 - mu2)
    powers1 = _powers(mu1, k)  # (n_k, m)
    if np.all(root.imag != 0.0):  # every mode underdamped: 2 Re(c1 mu1^k), in real arithmetic
        out = (2.0 * c1.real)[None] * powers1.real[:, None, :]
        out -= (2.0 * c1.imag)[None] * powers1.imag[:, None, :]
        return out
    powers2 = _powers(mu2, k)
    return (c1[None] * powers1[:, None, :] + c2[None] * powers2[:, None, :]).real


# --------------------------------------------------------------------------- one group
@dataclass(frozen=True)
class _Group:
    """What the crossings of one (speed, lateral position, wheel layout) share. Step-major."""

    grid: CrossingGrid
    x_all: np.ndarray  # (n_wheels, n_vehicle_steps)
    phi_w: np.ndarray  # (n_loaded, n_wheels, n_modes): mode shapes under the wheels
    phi_w_t: np.ndarray  # (n_loaded, n_modes, n_wheels)
    residual_out: np.ndarray  # (n_out_loaded, n_wheels, n_sensors) at the output samples, or empty
    n_loaded: int  # bridge-window samples that can carry a wheel: 0 .. n_crossing
    n_use: int  # bridge-window samples of the vehicle computations (one more with a tail)
    out_j: np.ndarray  # bridge-window index of every output sample (lead samples excluded)
    n_lead_out: int


def _prepare_group(
    solver: ModalSolver, vehicle: Any, speed_m_s: float, lane_centre_y_m: float, settings: dict
) -> _Group:
    dt_s, downsample = settings["dt_s"], settings["downsample"]
    grid = crossing_grid(
        solver.bridge.span_m,
        float(np.max(vehicle.wheel_offset_m)),
        speed_m_s,
        dt_s,
        settings["approach_m"],
        settings["lead_s"],
        settings["tail_s"],
    )
    x_all, y = wheel_positions(vehicle, grid, lane_centre_y_m)
    start = grid.bridge_start
    n_loaded = grid.n_crossing + 1
    # With a tail, the single solver's grid goes on after the crossing, so its rate of the
    # contact elevation at the last crossing step is a central difference: one more sample.
    n_use = n_loaded + (1 if grid.n_tail > 0 else 0)
    rows = _wheel_rows(solver.bridge, x_all[:, start : start + n_loaded], y)
    n_modes, n_sensors = solver.n_modes, solver.n_sensors
    columns = solver.wheel_columns[:, : n_modes + (n_sensors if solver.static_correction else 0)]
    values = _per_wheel(rows, np.ascontiguousarray(columns), vehicle.n_wheels)  # (w, col, j)
    values = values.transpose(2, 0, 1)  # (j, w, col)
    # Record sample r is bridge-window index r - n_lead + 1 (index 0: the at-rest step before entry).
    record = np.arange(0, grid.n_lead + grid.n_record, downsample)
    n_lead_out = int(np.count_nonzero(record < grid.n_lead))
    out_j = record[n_lead_out:] - grid.n_lead + 1
    loaded_out = out_j[out_j < n_loaded]
    phi_w = np.ascontiguousarray(values[:, :, :n_modes])
    return _Group(
        grid=grid,
        x_all=x_all,
        phi_w=phi_w,
        phi_w_t=np.ascontiguousarray(phi_w.transpose(0, 2, 1)),
        residual_out=np.ascontiguousarray(values[loaded_out][:, :, n_modes:]),
        n_loaded=n_loaded,
        n_use=n_use,
        out_j=out_j,
        n_lead_out=n_lead_out,
    )


def _run_chunk(
    solver: ModalSolver, group: _Group, crossings: Sequence[Crossing], settings: dict, road_cache: dict
) -> list[CrossingStrain]:
    """The uncoupled iteration for crossings of one group and one vehicle.

    Arrays are step-major, (step, crossing, wheel or mode): every contraction over
    wheels or modes is one batched matrix product per step, with no transposes.
    """
    dt_s = settings["dt_s"]
    vehicle = crossings[0].vehicle
    if any(c.vehicle is not vehicle for c in crossings):
        raise ValueError("a chunk holds one vehicle (see plan_groups)")
    grid, start = group.grid, group.grid.bridge_start
    n_batch, n_use, n_loaded = len(crossings), group.n_use, group.n_loaded
    n_wheels, n_modes = group.x_all.shape[0], solver.n_modes
    stop = start + n_use  # vehicle steps computed: 0 .. stop - 1

    # Vehicle on its road, once per distinct road of the chunk. The road is a profile
    # along x: wheels at one offset behind the front axle see one elevation.
    _, first_wheel, wheel_source = np.unique(vehicle.wheel_offset_m, return_index=True, return_inverse=True)
    x_sources = group.x_all[first_wheel, :stop]
    slot: dict[int, int] = {}
    for c in crossings:
        slot.setdefault(id(c.road), len(slot))
    z = np.empty((stop, len(slot), first_wheel.size))
    for c in crossings:
        key = (id(c.road), stop, x_sources[:, -1].tobytes())
        if key not in road_cache:  # the same road at the same wheel positions: computed once
            road_cache[key] = (c.road, np.ascontiguousarray(_road_elevation(c.road, x_sources).T))
        z[:, slot[id(c.road)], :] = road_cache[key][1]
    by_road = _vehicle_forces_steps(vehicle, z, dt_s, first=start, wheel_source=wheel_source)
    forces_road = by_road[:, [slot[id(c.road)] for c in crossings], :]  # (n_use, K, n_wheels)

    filters = solver.filter_bank(dt_s)
    b0 = np.array([b[0] for b, _ in filters])
    a1 = np.array([a[1] for _, a in filters])
    a2 = np.array([a[2] for _, a in filters])
    forces = forces_road.copy()
    previous: np.ndarray | None = None
    q_final = np.empty((n_loaded, n_batch, n_modes))  # replaced by the first iteration's q
    p_final = np.empty((2, n_batch, n_modes))
    iterations = np.zeros(n_batch, dtype=np.int64)
    history: list[list[float]] = [[] for _ in range(n_batch)]
    active = np.arange(n_batch)
    # Moving forces do not feel the bridge: one bridge solution, as in the single solver.
    rigid = vehicle.n_dof == 0
    for _iteration in range(1, settings["max_iterations"] + 1):
        f_active = forces[:n_loaded, active, :] if active.size < n_batch else forces[:n_loaded]
        modal_force = np.matmul(f_active, group.phi_w)  # (j, K, m)
        q = np.empty_like(modal_force)
        for j, (b, a) in enumerate(filters):  # the single solver's filters, along the step axis
            q[:, :, j] = scipy.signal.lfilter(b, a, modal_force[:, :, j], axis=0)
        p_final[:, active] = modal_force[-2:]
        w_active = np.matmul(q, group.phi_w_t)  # (j, K, w): deflection under the wheels
        iterations[active] += 1
        if active.size == n_batch:
            q_final = q
        else:
            q_final[:, active] = q
        if rigid:
            break
        done = np.zeros(active.size, dtype=bool)
        if previous is not None:
            change = np.abs(w_active - previous).max(axis=(0, 2))
            scale = np.abs(w_active).max(axis=(0, 2))
            for i, row in enumerate(active.tolist()):
                history[row].append(float(change[i] / scale[i]) if scale[i] > 0 else 0.0)
            done = change <= np.maximum(settings["tolerance"] * scale, settings["floor_m"])
        keep = ~done
        active, previous, w_keep = active[keep], w_active[:, keep], w_active[:, keep]
        if active.size == 0:
            break
        # Vehicle correction F(w) - P for the crossings still iterating (vbi._vehicle_correction):
        # two zero steps in front, w zero after the crossing.
        padded = np.zeros((_PAD_STEPS + n_use, active.size, n_wheels))
        padded[_PAD_STEPS : _PAD_STEPS + n_loaded] = w_keep
        correction = _vehicle_forces_steps(vehicle, padded, dt_s, first=_PAD_STEPS)
        correction -= vehicle.static_wheel_load_n
        forces[:, active] = forces_road[:, active] - correction
    else:
        raise ConvergenceError(
            f"VBI iteration did not converge in {settings['max_iterations']} bridge solutions at "
            f"{crossings[0].speed_m_s} m/s for {active.size} of {n_batch} crossings"
        )

    # Gauge strain at the output samples: modes (loaded part and free tail) + static correction.
    out_rows_t = np.ascontiguousarray(solver.modal_output_rows[: solver.n_sensors].T)  # (m, n_s)
    loaded = group.out_j < n_loaded
    j_loaded, j_tail = group.out_j[loaded], group.out_j[~loaded]
    # Output samples are every ``downsample``-th step: a strided view, not a gather.
    take = (
        slice(int(j_loaded[0]), int(j_loaded[-1]) + 1, settings["downsample"])
        if j_loaded.size
        else slice(0, 0)
    )
    q_out = np.empty((group.out_j.size, n_batch, n_modes))
    q_out[: j_loaded.size] = q_final[take]
    if j_tail.size:
        # Free vibration: the modal filters run on from their final state with no load.
        q_out[j_loaded.size :] = _free_vibration(b0, a1, a2, p_final, q_final[-2:], j_tail - n_loaded)
    strain = q_out @ out_rows_t  # (n_out, K, n_s)
    if solver.static_correction:
        strain[: j_loaded.size] += np.matmul(forces[take], group.residual_out)
    strain *= 1e6
    n_out = group.n_lead_out + group.out_j.size
    rate_hz = 1.0 / (dt_s * settings["downsample"])
    tail_out = int(np.count_nonzero(group.out_j > grid.n_crossing))
    min_force = forces[1 : grid.n_crossing + 1].min(axis=(0, 2))
    records = np.zeros((n_batch, solver.n_sensors, n_out))
    records[:, :, group.n_lead_out :] = strain.transpose(1, 2, 0)
    results = []
    for k, c in enumerate(crossings):
        results.append(
            CrossingStrain(
                speed_m_s=float(c.speed_m_s),
                sampling_rate_hz=rate_hz,
                strain_microstrain=records[k],
                iterations=int(iterations[k]),
                convergence_history=tuple(history[k]),
                min_wheel_force_n=float(min_force[k]),
                n_lead=group.n_lead_out,
                n_tail=tail_out,
            )
        )
    return results


# --------------------------------------------------------------------------- entry points
def _settings(
    dt_s: float,
    approach_m: float,
    lead_s: float,
    tail_s: float,
    downsample: int,
    tolerance: float,
    floor_m: float,
    max_iterations: int,
) -> dict:
    if downsample < 1 or int(downsample) != downsample:
        raise ValueError("downsample must be a positive integer")
    return {
        "dt_s": float(dt_s),
        "approach_m": float(approach_m),
        "lead_s": float(lead_s),
        "tail_s": float(tail_s),
        "downsample": int(downsample),
        "tolerance": float(tolerance),
        "floor_m": float(floor_m),
        "max_iterations": int(max_iterations),
    }


def _group_key(c: Crossing) -> tuple:
    v = c.vehicle
    layout = (np.asarray(v.wheel_offset_m).tobytes(), np.asarray(v.wheel_lateral_m).tobytes())
    return (float(c.speed_m_s), float(c.lane_centre_y_m), layout)


def plan_groups(crossings: Sequence[Crossing], batch_size: int = DEFAULT_BATCH_SIZE) -> list[list[int]]:
    """Indices of the crossings in chunks of at most ``batch_size``.

    A chunk lies in one group (speed, lateral position, wheel layout: shared wheel
    rows) and holds one vehicle (one Newmark recurrence for the whole chunk); the
    chunks of a group are consecutive, so that its wheel rows are computed once.
    """
    groups: dict[tuple, dict[int, list[int]]] = {}
    for i, c in enumerate(crossings):
        groups.setdefault(_group_key(c), {}).setdefault(id(c.vehicle), []).append(i)
    chunks = []
    for by_vehicle in groups.values():
        for members in by_vehicle.values():
            for begin in range(0, len(members), batch_size):
                chunks.append(members[begin : begin + batch_size])
    return chunks


def simulate_crossings(
    solver: ModalSolver,
    crossings: Sequence[Crossing],
    *,
    dt_s: float = DEFAULT_DT_S,
    approach_m: float = DEFAULT_APPROACH_M,
    lead_s: float = 0.0,
    tail_s: float = 0.0,
    downsample: int = 1,
    tolerance: float = CONVERGENCE_TOLERANCE,
    floor_m: float = CONVERGENCE_FLOOR_M,
    max_iterations: int = MAX_ITERATIONS,
    batch_size: int = DEFAULT_BATCH_SIZE,
    processes: int = 1,
    reduce: Callable[[CrossingStrain], Any] | None = None,
) -> list[Any]:
    """Simulate many crossings; the strain at the gauges of each (or ``reduce`` of it), in input order.

    Parameters
    ----------
    solver : ModalSolver
        Bridge, gauges and modes (precomputed once, shared by every crossing).
    crossings : sequence of Crossing
        Vehicle, speed, lateral position and road of every crossing.
    dt_s, approach_m, lead_s, tail_s, tolerance, floor_m, max_iterations
        As :func:`simulator.vbi.simulate_crossing`.
    downsample : int
        Keep every ``downsample``-th sample of the record (the passage's rate).
    batch_size : int
        Crossings of one group integrated together.
    processes : int
        Worker processes (fork); 1 runs in this process. The workers inherit the solver
        and the crossings; only results travel back.
    reduce : callable, optional
        Applied to every :class:`CrossingStrain` where it is computed (in the worker), e.g.
        the DAF per gauge: a year of records at 1000 Hz is ~20 GB, its DAFs 12 MB.

    Returns
    -------
    list of CrossingStrain, or of ``reduce``'s results
    """
    if not isinstance(solver, ModalSolver):
        raise TypeError("the batched engine runs the modal solver")
    settings = _settings(dt_s, approach_m, lead_s, tail_s, downsample, tolerance, floor_m, max_iterations)
    chunks = plan_groups(crossings, batch_size)
    if processes > 1 and len(chunks) > 1:
        return _simulate_parallel(solver, crossings, chunks, settings, processes, reduce)
    results: list[Any] = [None] * len(crossings)
    _simulate_chunks(solver, crossings, chunks, settings, results, reduce)
    return results


def _simulate_chunks(
    solver: ModalSolver,
    crossings: Sequence[Crossing],
    chunks: Sequence[Sequence[int]],
    settings: dict,
    results: list,
    reduce: Callable[[CrossingStrain], Any] | None = None,
) -> None:
    prepared: tuple[tuple, _Group] | None = None
    road_cache: dict = {}  # road elevation under the wheels, per road, for the current speed
    for chunk in chunks:
        first = crossings[chunk[0]]
        key = _group_key(first)
        if prepared is not None and prepared[0][0] != key[0]:
            road_cache.clear()
        if prepared is None or prepared[0] != key:  # chunks of a group are consecutive
            prepared = (
                key,
                _prepare_group(solver, first.vehicle, first.speed_m_s, first.lane_centre_y_m, settings),
            )
        for i, r in zip(
            chunk, _run_chunk(solver, prepared[1], [crossings[i] for i in chunk], settings, road_cache)
        ):
            results[i] = r if reduce is None else reduce(r)


# Parallel: forked workers inherit the solver and the crossings (nothing large is pickled
# on the way in); each returns the strain of its share of the chunks.
_FORKED: dict[str, Any] = {}


def _worker(chunk_ids: Sequence[int]) -> list[tuple[int, Any]]:
    solver, crossings, chunks, settings = (
        _FORKED["solver"],
        _FORKED["crossings"],
        _FORKED["chunks"],
        _FORKED["settings"],
    )
    mine = [chunks[i] for i in chunk_ids]
    results: list = [None] * len(crossings)
    _simulate_chunks(solver, crossings, mine, settings, results, _FORKED["reduce"])
    return [(i, results[i]) for chunk in mine for i in chunk]


def _simulate_parallel(
    solver: ModalSolver,
    crossings: Sequence[Crossing],
    chunks: list[list[int]],
    settings: dict,
    processes: int,
    reduce: Callable[[CrossingStrain], Any] | None,
) -> list[Any]:
    _FORKED.update(solver=solver, crossings=crossings, chunks=chunks, settings=settings, reduce=reduce)
    try:
        # Contiguous shares keep a group's chunks together (few preparations per group);
        # four shares per worker even out the load.
        per = math.ceil(len(chunks) / (4 * processes))
        shares = [list(range(i, min(i + per, len(chunks)))) for i in range(0, len(chunks), per)]
        results: list = [None] * len(crossings)
        with ProcessPoolExecutor(max_workers=processes, mp_context=get_context("fork")) as pool:
            for part in pool.map(_worker, shares):
                for i, r in part:
                    results[i] = r
        return results
    finally:
        _FORKED.clear()
