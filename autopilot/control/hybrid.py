"""The hybrid controller (paper §3, Figure 2): a kinematic law (outer loop, V_c) feeding a
dynamic law (inner loop, tau). BB + BSMC is the paper's proposal; any pairing works.

One step is one call of the compiled kernel ``law_kernels.hybrid_step`` over every vehicle of
the batch (autopilot/control/law_kernels.py: the single implementation of the equations); the
controller shapes the inputs, keeps both loops' state and hands out views of the kernel's
output block.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.control import law_kernels as lk
from autopilot.control._checks import (
    check_batch_shape,
    check_dt,
    check_estimate,
    check_reference,
    finite_array,
)
from autopilot.control.dynamic import SlidingModeBase
from autopilot.control.kinematic import Backstepping, kernel_block
from autopilot.state import Command, Estimate, NonFiniteInputError, Reference

Array = NDArray[np.float64]


class HybridController:
    """Kinematic law then dynamic law, one ``step`` per control period.

    ``name`` is ``"<KIN>+<DYN>"`` (e.g. ``"BB+BSMC"``). The step checks every input first and
    commits the state of both loops only when both have succeeded, so a rejected step (NaN/inf
    input: NonFiniteInputError; a changed batch shape: ValueError) leaves the controller as it was.
    """

    def __init__(self, kinematic: Backstepping, dynamic: SlidingModeBase) -> None:
        self.kinematic = kinematic
        self.dynamic = dynamic
        self.name = f"{kinematic.name}+{dynamic.name}"
        # The internals' keys (and the output block's rows they view), in the order they were
        # always handed out: the kinematic law's, V_c_dot, the dynamic law's.
        self._internal_rows = (*kinematic._internal_rows, ("vc_dot", lk.VC_DOT),
                               *dynamic._internal_rows)
        self._rows: dict[str, int] = dict(self._internal_rows)  # every Command's ``rows``
        self._layout: _Layout | None = None

    def reset(self) -> None:
        """Both loops back to the state of a fresh object (the next step is engage)."""
        self.kinematic.reset()
        self.dynamic.reset()

    @property
    def elapsed(self) -> float:
        """Time since engage (s)."""
        return self.dynamic.elapsed

    def _check(self, estimate: Estimate, reference: Reference, achieved_tau: ArrayLike | None) -> None:
        """Every input check, in order; raises on the first bad input."""
        check_estimate(estimate, with_acceleration=self.dynamic.uses_estimated_acceleration)
        check_reference(reference)
        if achieved_tau is not None:
            finite_array("achieved_tau", achieved_tau)

    def step(self, estimate: Estimate, reference: Reference, dt: float,
             achieved_tau: ArrayLike | None = None) -> Command:
        """One control period ``dt`` (s): the estimate (NED pose, body FRD velocity, optional
        acceleration) and the NED reference give ``Command(velocity=V_c, tau, internals)``, tau
        the soft-started body wrench (N, N, N m). ``achieved_tau`` is the wrench the allocator
        achieved for the previous command (drives the integral's anti-windup).

        internals: ``"e_ned"``, ``"L_kin"`` (BB), ``"vc_dot"``, ``"S"``, ``"e_vel"``,
        ``"e_vel_dot"``, ``"integral"``, ``"tau_eq"``, ``"tau_raw"``, ``"tau_ff"``,
        ``"tau_accel"``, ``"tau_e"``, ``"tau_hydro"``, ``"tau_switch"``, ``"L_dyn"`` (BSMC): views
        of this step's own block (shared by nothing the controller later modifies), which the
        Command also hands out as ``block`` with the row map ``rows`` (the same object at every
        step).

        Shapes: (3,) for one vehicle, or any leading batch axes (..., 3); the inputs broadcast as
        numpy's do (one reference row may serve a whole batch).

        The common step (float64 arrays of the batch shape the laws already hold, or single
        rows (3,) of a batch, and a ``VehicleModel``'s C + D) goes to the kernel as it is: the
        shapes were validated by the step that fixed them, and the kernel checks the values.
        """
        if type(dt) is not float or not 0.0 < dt < math.inf:
            dt = check_dt(dt)
        kin, dyn = self.kinematic, self.dynamic
        nu_dot = estimate.nu_dot if dyn._uses_estimated_acceleration else None
        shape = kin._shape
        flats = None
        if shape is not None and shape == dyn._shape and not dyn._python_hydro:
            flats = _held_shape(estimate.eta, estimate.nu, nu_dot, reference.eta,
                                reference.eta_dot, reference.eta_ddot, achieved_tau, shape)
        if flats is None or shape is None:
            return self._shaped_step(estimate, reference, dt, achieved_tau, nu_dot)
        eta, nu, nu_dot_f, r_eta, r_dot, r_ddot, achieved = flats
        layout = self._layout
        if layout is None or layout[0] != shape:
            layout = self._layout = _block_layout(shape)
        _, block_shape, kernel_shape, kin_rows, dyn_rows = layout
        block = np.empty(block_shape)
        kblock = block if kernel_shape is None else block.reshape(kernel_shape)
        elapsed = dyn._elapsed + dt
        flags = dyn._flags(nu_dot, achieved_tau, None)  # started: the laws hold their shape
        if kin._has_filter:
            flags |= lk.F_FILTER
        args = (kin._kp, dyn._dp, eta, nu, nu_dot_f, r_eta, r_dot, r_ddot, achieved, lk.NO_VECTOR,
                flags, dt, elapsed, kin._state, dyn._state, kblock)
        try:
            status = lk.hybrid_step(*args)  # type: ignore[arg-type]
        except TypeError:  # an array the compiled kernel was not built for: lk.call copies it
            status = lk.call(lk.hybrid_step, args)
        if status:  # a NaN or an infinity: nothing was committed; the checks name the input
            self._check(estimate, reference, achieved_tau)
            raise NonFiniteInputError("the estimate, the reference or achieved_tau is not finite")
        kin._commit_state(kblock[kin_rows])
        dyn._commit_state(kblock[dyn_rows], elapsed)
        return Command.of_block(block[lk.VC], block[lk.TAU], block, self._rows)

    def _shaped_step(self, estimate: Estimate, reference: Reference, dt: float,
                     achieved_tau: ArrayLike | None, nu_dot: ArrayLike | None) -> Command:
        """The step of any input: its arrays converted and broadcast to the kernel's layout, the
        batch shape checked against the one the laws hold (the first step after reset fixes it)."""
        kin, dyn = self.kinematic, self.dynamic
        if dyn._python_hydro:  # a model other than VehicleModel: its C + D computed here
            self._check(estimate, reference, achieved_tau)
            hydro = dyn._hydro(estimate.nu)
        else:
            hydro = None
        eta, nu, r_eta = estimate.eta, estimate.nu, reference.eta
        r_dot, r_ddot = reference.eta_dot, reference.eta_ddot
        prepared = lk.flat_inputs((eta, nu, nu_dot, r_eta, r_dot, r_ddot, achieved_tau, hydro))
        if prepared is None:  # a vector without a trailing axis of 3: the checks name it
            self._check(estimate, reference, achieved_tau)
            raise ValueError("the estimate, the reference and achieved_tau must have a "
                             "trailing axis of 3")
        lead, (eta, nu, nu_dot_f, r_eta, r_dot, r_ddot, achieved, hydro_f) = prepared
        shape = (*lead, 3)
        if shape != kin._shape or shape != dyn._shape:
            if kin._shape is not None or dyn._shape is not None:
                self._check(estimate, reference, achieved_tau)  # a bad value is named first
            check_batch_shape(kin.name, kin._shape, shape)
            check_batch_shape(dyn.name, dyn._shape, shape)
        block, kblock, n = kernel_block(lead)
        elapsed = dt if dyn._state is None else dyn._elapsed + dt
        status = lk.call(lk.hybrid_step, (
            kin._kp, dyn._dp, eta, nu, nu_dot_f, r_eta, r_dot, r_ddot, achieved, hydro_f,
            kin._flags() | dyn._flags(nu_dot, achieved_tau, hydro), dt, elapsed,
            kin._old_state(n), dyn._old_state(n), kblock))
        if status:  # a NaN or an infinity: nothing was committed; the checks name the input
            self._check(estimate, reference, achieved_tau)
            raise NonFiniteInputError("the estimate, the reference or achieved_tau is not finite")
        kin._commit(shape, kblock, n)
        dyn._commit(shape, kblock, n, elapsed)
        return Command.of_block(block[lk.VC], block[lk.TAU], block, self._rows)


_VECTOR = (3,)
_F64 = np.dtype(np.float64)
_Layout = tuple[tuple[int, ...], tuple[int, ...], "tuple[int, int] | None", slice, slice]


def _held_shape(eta: Array, nu: Array, nu_dot: Array | None, r_eta: Array, r_dot: Array,
                r_ddot: Array, achieved: ArrayLike | None,
                shape: tuple[int, ...]) -> tuple[Array, ...] | None:
    """The step's inputs (the estimate's eta, nu and nu_dot, the reference's three, achieved_tau;
    nu_dot and achieved_tau None when absent) in the kernel's layout when each is a float64
    ndarray of the batch shape ``shape`` that the laws hold, or a single row (3,) of that batch
    with at least one input of ``shape`` (so the step's batch shape is ``shape``): flat views,
    nothing converted. None for anything else (the shaped step converts, broadcasts and checks)."""
    f64 = _F64
    try:
        if (eta.shape == shape and nu.shape == shape and r_eta.shape == shape
                and r_dot.shape == shape and r_ddot.shape == shape and eta.dtype is f64
                and nu.dtype is f64 and r_eta.dtype is f64 and r_dot.dtype is f64
                and r_ddot.dtype is f64
                and (nu_dot is None or (nu_dot.shape == shape and nu_dot.dtype is f64))
                and (achieved is None or (achieved.shape == shape  # type: ignore[union-attr]
                                          and achieved.dtype is f64))):  # type: ignore[union-attr]
            nd = lk.NO_VECTOR if nu_dot is None else nu_dot
            ach = lk.NO_VECTOR if achieved is None else achieved
            if shape == _VECTOR:  # one vehicle, the service's case: the arrays as they are
                return eta, nu, nd, r_eta, r_dot, r_ddot, ach  # type: ignore[return-value]
            return (eta.ravel(), nu.ravel(), nd.ravel(), r_eta.ravel(), r_dot.ravel(),
                    r_ddot.ravel(), ach.ravel())  # type: ignore[union-attr]
    except AttributeError:  # a list or a scalar: the shaped step converts it
        return None
    if shape == _VECTOR:
        return None
    # A batch with single rows among its inputs (one reference row for every vehicle).
    flats: list[Array] = []
    full = False
    for x in (eta, nu, nu_dot, r_eta, r_dot, r_ddot, achieved):
        if x is None:
            flats.append(lk.NO_VECTOR)
            continue
        if type(x) is not np.ndarray or x.dtype is not f64:
            return None
        s = x.shape
        if s == shape:
            flats.append(x.ravel())  # a view of a C-contiguous array (else a copy)
            full = True
        elif s == _VECTOR:
            flats.append(x)
        else:
            return None
    return tuple(flats) if full else None


def _block_layout(shape: tuple[int, ...]) -> _Layout:
    """``(shape, block shape (ROWS, *lead, 3), kernel view shape (ROWS N, 3) or None for one
    vehicle, the kernel view's rows of the kinematic state, of the dynamic state)`` of the batch
    shape ``shape`` of N vehicles (``kinematic.kernel_block``'s layout)."""
    lead = shape[:-1]
    n = math.prod(lead)
    kin_rows = slice(lk.KIN_STATE * n, (lk.KIN_STATE + lk.N_KIN_STATE) * n)
    dyn_rows = slice(lk.DYN_STATE * n, (lk.DYN_STATE + lk.N_DYN_STATE) * n)
    if not lead:
        return shape, (lk.ROWS, 3), None, kin_rows, dyn_rows
    return shape, (lk.ROWS, *lead, 3), (lk.ROWS * n, 3), kin_rows, dyn_rows
