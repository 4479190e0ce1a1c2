"""Kinematic (outer-loop) laws: conventional backstepping "CB" (paper eq. 8) and bioinspired
backstepping "BB" (paper eq. 11), as docs/control-law.md describes them (surge line with sin/cos fixed).

Inertial-frame tracking error (NED): ``e = [x_r - x, y_r - y, wrap(psi_r - psi)]``. Commanded body
FRD velocity ``V_c = [u_c, v_c, r_c]`` (m/s, m/s, rad/s):

    u_c = k_a ( q1 cos psi + q2 sin psi) + u_r cos e_psi - v_r sin e_psi
    v_c = k_a (-q1 sin psi + q2 cos psi) + u_r sin e_psi + v_r cos e_psi
    r_c = r_r + k_b q3

with ``q = e`` for CB and ``q = L`` (shunting outputs driven by e, eq. 7) for BB, and
``V_r = [u_r, v_r, r_r] = J(psi_r)^T eta_r_dot`` (eq. jac). Under perfect velocity tracking this
gives ``e_x_dot = -k_a q1``, ``e_y_dot = -k_a q2``, ``e_psi_dot = -k_b q3`` (eq. 23-27).
Equation numbers are the paper's LaTeX labels (docs/control-law.md, equation numbers; CB is printed (10)).

``V_c_dot``, which the dynamic law needs, is never a raw difference. ``vc_dot_source``:

- ``"analytic"`` (config/controller.yaml): the chain rule of the law above, with psi_dot = r and
  e_dot taken from the estimate's velocity and the reference's derivatives, and for BB L_dot
  from the shunting ODE (eq. 7) at the current L and e. No differencing at all.
- ``"filtered"``: a first-order low-pass of the difference of successive V_c (time constant
  ``vc_dot_time_constant``, s); 0 on the first step after reset.

Every array may carry leading batch axes (any number; the arrays broadcast as numpy's do, e.g. one
reference for a whole batch); state (L, filter memory) is per vehicle and is shaped lazily by the
first step after ``reset()``. The equations are written once, in the compiled kernel
autopilot/control/law_kernels.py (``kinematic_step``; the hybrid controller's ``hybrid_step``
runs the same code); this module validates, shapes the inputs and hands out views of the
kernel's output block.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.control import law_kernels as lk
from autopilot.control._checks import (
    KernelParameter,
    check_batch_shape,
    check_dt,
    check_estimate,
    check_reference,
    positive_vector,
)
from autopilot.state import Estimate, Reference

Array = NDArray[np.float64]

VC_DOT_SOURCES = ("analytic", "filtered")


@dataclass(frozen=True)
class KinematicOutput:
    """A kinematic law's output: ``velocity`` V_c and ``velocity_dot`` V_c_dot, body FRD,
    shape (..., 3), units (m/s, m/s, rad/s) and (m/s^2, m/s^2, rad/s^2); ``internals`` holds
    ``"e_ned"`` (the NED tracking error, m, m, rad) and for BB ``"L_kin"`` (shunting outputs)."""

    velocity: Array
    velocity_dot: Array
    internals: dict[str, Array] = field(default_factory=dict)


def kernel_block(lead: tuple[int, ...]) -> tuple[Array, Array, int]:
    """A fresh output block for the batch shape ``lead``: ``(block, kernel_view, N)`` with block
    (ROWS, *lead, 3), its (ROWS N, 3) view for the kernels (law_kernels' layout) and N the
    number of vehicles."""
    if not lead:
        block = np.empty((lk.ROWS, 3))
        return block, block, 1
    block = np.empty((lk.ROWS, *lead, 3))
    n = math.prod(lead)
    return block, block.reshape(lk.ROWS * n, 3), n


class Backstepping:
    """The common backstepping law of eq. 8/11; subclasses choose q (the error or its shunting).

    ``k_a`` (1/s) and ``k_b`` (1/s) are the position and heading gains; ``vc_dot_source`` and
    ``vc_dot_time_constant`` (s) choose how V_c_dot is obtained (module docstring). No defaults:
    the paper's values are config/controller.yaml's (``registry.build_controller``).
    """

    name = "backstepping"
    _internal_rows: tuple[tuple[str, int], ...] = (("e_ned", lk.E_NED),)

    def __init__(self, k_a: float, k_b: float, *, vc_dot_source: str,
                 vc_dot_time_constant: float) -> None:
        self._kp = np.zeros(lk.N_KP)
        self.k_a = k_a
        self.k_b = k_b
        self.vc_dot_source = vc_dot_source    # validated by the property setter
        self.vc_dot_time_constant = vc_dot_time_constant
        self.reset()

    # -- gains and options: validated, and written to the kernel's parameters -------------------
    k_a = KernelParameter("_kp", lk.KP_KA, "Position gain (1/s).")
    k_b = KernelParameter("_kp", lk.KP_KB, "Heading gain (1/s).")
    vc_dot_time_constant = KernelParameter("_kp", lk.KP_TC,
                                           'Time constant (s) of the ``"filtered"`` V_c_dot.')

    @property
    def vc_dot_source(self) -> str:
        """How V_c_dot is obtained: ``"analytic"`` or ``"filtered"`` (module docstring)."""
        return self._vc_dot_source

    @vc_dot_source.setter
    def vc_dot_source(self, source: str) -> None:
        if source not in VC_DOT_SOURCES:  # a tuple: an unhashable value gets this error too
            raise ValueError(f"vc_dot_source must be one of {', '.join(VC_DOT_SOURCES)}; got {source!r}")
        self._vc_dot_source = source
        self._kp[lk.KP_FILTERED] = 1.0 if source == "filtered" else 0.0

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state of a fresh object: the next step starts from engage."""
        self._shape: tuple[int, ...] | None = None
        self._state: Array | None = None  # (3 N, 3): L, previous V_c, filtered V_c_dot
        self._has_filter = False

    def _old_state(self, n: int) -> Array:
        """The state the kernel reads (zeros at engage: L = 0, no filter memory)."""
        return np.zeros((lk.N_KIN_STATE * n, 3)) if self._state is None else self._state

    def _flags(self) -> int:
        return lk.F_FILTER if self._has_filter else 0

    def _commit(self, shape: tuple[int, ...], kernel_block: Array, n: int) -> None:
        """Keep the state the kernel wrote into ``kernel_block`` of ``n`` vehicles (rows never
        handed out) for the batch shape ``shape``."""
        self._shape = shape
        self._commit_state(kernel_block[lk.KIN_STATE * n:(lk.KIN_STATE + lk.N_KIN_STATE) * n])

    def _commit_state(self, state: Array) -> None:
        """Keep ``state``, the rows KIN_STATE of a step's kernel block, as the law's state (the
        batch shape unchanged)."""
        self._state = state
        if not self._has_filter and self._vc_dot_source == "filtered":
            self._has_filter = True

    # -- the law -----------------------------------------------------------------------------
    def step(self, estimate: Estimate, reference: Reference, dt: float) -> KinematicOutput:
        """V_c for the pose/velocity ``estimate`` (NED pose, body FRD velocity) and the NED
        ``reference``, after a control period ``dt`` (s). Raises NonFiniteInputError on NaN/inf
        input, before any state changes."""
        dt = check_dt(dt)
        check_estimate(estimate, with_acceleration=False)
        check_reference(reference)
        output, commit = self.compute(estimate, reference, dt)
        commit()
        return output

    def compute(self, estimate: Estimate, reference: Reference, dt: float
                ) -> tuple[KinematicOutput, Callable[[], None]]:
        """The step without input checks and without touching state: returns ``(output, commit)``
        where ``commit()`` stores the new state. The law is ``law_kernels.kinematic_step``."""
        prepared = lk.flat_inputs((estimate.eta, estimate.nu, reference.eta, reference.eta_dot,
                                   reference.eta_ddot))
        if prepared is None:  # a vector without a trailing axis of 3: the checks name it
            check_estimate(estimate, with_acceleration=False)
            check_reference(reference)
            raise ValueError("the estimate and the reference must have a trailing axis of 3")
        lead, (eta, nu, r_eta, r_dot, r_ddot) = prepared
        shape = (*lead, 3)
        check_batch_shape(self.name, self._shape, shape)
        block, kblock, n = kernel_block(lead)
        lk.call(lk.kinematic_step, (self._kp, eta, nu, r_eta, r_dot, r_ddot, self._flags(),
                                    float(dt), self._old_state(n), kblock))
        output = KinematicOutput(block[lk.VC], block[lk.VC_DOT],
                                 {key: block[row] for key, row in self._internal_rows})

        def commit() -> None:
            self._commit(shape, kblock, n)

        return output, commit


class ConventionalBackstepping(Backstepping):
    """CB, paper eq. 8 (docs/control-law.md): q = e, the NED tracking error. Gains k_a (1/s) on
    position, k_b (1/s) on heading. V_c jumps with the initial error at engage."""

    name = "CB"


class BioinspiredBackstepping(Backstepping):
    """BB, paper eq. 11 (docs/control-law.md): q = L, shunting outputs (eq. 7) driven by the NED
    error, bounded in (-D, B), so |V_c - R(e_psi) V_r| <= k_a (B_1 + B_2) in surge/sway and
    k_b B_3 in yaw whatever the initial error: no speed jump at engage.

    Each step advances L exactly over ``dt`` with the *current* error held (docs/control-law.md,
    exact step), then uses the new L; the analytic V_c_dot takes L_dot from the ODE at the new L
    and the current error. ``A`` (1/s) is the passive decay rate, ``B``, ``D`` the upper and
    lower bounds (dimensionless, as the errors they are driven by are in m and rad).
    """

    name = "BB"
    _internal_rows = (("e_ned", lk.E_NED), ("L_kin", lk.L_KIN))

    def __init__(self, k_a: float, k_b: float, A: object, B: object, D: object, *,
                 vc_dot_source: str, vc_dot_time_constant: float) -> None:
        self.A = positive_vector("A", A)
        self.B = positive_vector("B", B)
        self.D = positive_vector("D", D)
        super().__init__(k_a, k_b, vc_dot_source=vc_dot_source,
                         vc_dot_time_constant=vc_dot_time_constant)
        self._kp[lk.KP_BIO] = 1.0
        self._kp[lk.KP_A:lk.KP_A + 3] = self.A
        self._kp[lk.KP_B:lk.KP_B + 3] = self.B
        self._kp[lk.KP_D:lk.KP_D + 3] = self.D
