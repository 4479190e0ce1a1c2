"""The hybrid controller (paper §3, Figure 2): a kinematic law (outer loop, V_c) feeding a
dynamic law (inner loop, tau). BB + BSMC is the paper's proposal; any pairing works.

One step is one call of the compiled kernel ``law_kernels.hybrid_step`` over every vehicle of
the batch (autopilot/control/law_kernels.py: the single implementation of the equations); the
controller shapes the inputs, keeps both loops' state and hands out views of the kernel's
output block.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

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
        of this step's own block (shared by nothing the controller later modifies).

        Shapes: (3,) for one vehicle, or any leading batch axes (..., 3); the inputs broadcast as
        numpy's do (one reference row may serve a whole batch).
        """
        dt = check_dt(dt)
        kin, dyn = self.kinematic, self.dynamic
        nu_dot = estimate.nu_dot if dyn._uses_estimated_acceleration else None
        if dyn._python_hydro:  # a model other than VehicleModel: its C + D computed here
            self._check(estimate, reference, achieved_tau)
            hydro = dyn._hydro(estimate.nu)
        else:
            hydro = None
        eta, nu, r_eta = estimate.eta, estimate.nu, reference.eta
        r_dot, r_ddot = reference.eta_dot, reference.eta_ddot
        try:  # one vehicle, the service's case: the arrays go to the kernel as they are
            one = (eta.shape == _VECTOR and nu.shape == _VECTOR and r_eta.shape == _VECTOR
                   and r_dot.shape == _VECTOR and r_ddot.shape == _VECTOR and hydro is None
                   and (nu_dot is None or nu_dot.shape == _VECTOR)
                   and (achieved_tau is None or achieved_tau.shape == _VECTOR))  # type: ignore[union-attr]
        except AttributeError:  # a list or a scalar: flat_inputs converts it
            one = False
        if one:
            lead: tuple[int, ...] = ()
            nu_dot_f = lk.NO_VECTOR if nu_dot is None else nu_dot
            achieved = lk.NO_VECTOR if achieved_tau is None else achieved_tau
            hydro_f = lk.NO_VECTOR
        else:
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
        return Command(block[lk.VC], block[lk.TAU],
                       {key: block[row] for key, row in self._internal_rows})


_VECTOR = (3,)
