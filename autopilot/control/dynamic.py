"""Dynamic (inner-loop) laws: sliding mode with sgn "SMC" (paper eq. chat), with saturation "SAT"
(eq. sat) and bioinspired "BSMC" (eq. 18), as docs/control-law.md describes them.

Equation numbers are the paper's LaTeX labels (docs/control-law.md, equation numbers); the printed
numbering differs: S is printed (15), tau_eq (19), the sgn law (21), SAT (22), BSMC (23).

Body FRD throughout. Velocity error ``e = V_c - V_a`` (m/s, m/s, rad/s), sliding surface (eq. 12)

    S = e_dot + 2 Gamma e + Gamma^2 int e

equivalent control (eq. 16, with e_ddot = k_s e_dot)

    tau_eq = M (V_c_dot + k_s e_dot / (2 Gamma) + Gamma e / 2) + C(V_a) V_a + D(V_a) V_a

and ``tau = tau_eq + switching(S)``. Written out in its inputs, with g = k_s / (2 Gamma),
``tau_eq = M (1 + g) V_c_dot - M g V_a_dot + M Gamma e / 2 + C(V_a) V_a + D(V_a) V_a``; the step's
internals carry each of these terms (``tau_ff``, ``tau_accel``, ``tau_e``, ``tau_hydro``) and the
switching term (``tau_switch``), which sum to ``tau_raw``: docs/smoothness.md measures each one's
share of the wrench's variation. The wrench sent is the soft-started (paper §4)
``tau_c = tau (1 - exp(-t / sigma))``, t the time since engage accumulated from the dt of each
step (the first step after reset has t = dt; sigma = 0 switches the soft start off).

Derivatives (never a raw difference of measurements): ``e_dot = V_c_dot - V_a_dot`` with
V_c_dot from the kinematic law (its noise-safe source) and V_a_dot by ``accel_source``:

- ``"estimate"`` (config/controller.yaml): ``estimate.nu_dot``, the estimator's model-predicted acceleration;
  when the estimate carries none, the ``"model"`` prediction below.
- ``"model"``: ``M^-1 (tau_applied - C(V_a) V_a - D(V_a) V_a)`` with tau_applied the wrench
  acting now: the ``achieved_tau`` passed in, else the previous command (zero at engage).
- ``"filtered"``: a first-order low-pass of the difference of successive estimated velocities
  (time constant ``accel_time_constant``, s); 0 on the first step after reset.

With "estimate" or "model", V_a_dot is predicted with the wrench of the previous step, so the
implicit equation tau_eq(tau) is solved by one fixed-point iteration per step; the iteration has a
mode that alternates sign each step and decays by the factor k_s / (2 Gamma) (0.5 with the
paper's gains), harmless alone but it is where a discontinuous switching term (SMC) feeds back.

Anti-windup (``anti_windup="conditional"``, config/controller.yaml's, conditional integration / clamping):
when ``achieved_tau`` (the wrench the allocator really produced for the previous command) differs
from that command on an axis by more than ``anti_windup_tolerance`` (relative, of 1 + |command|),
that axis is saturated and its integral is frozen, except when e would drive the integral back
out of saturation (e and the shortfall of opposite signs). ``"off"`` integrates always.

The equations are written once, in the compiled kernel autopilot/control/law_kernels.py
(``dynamic_step``; the hybrid controller's ``hybrid_step`` runs the same code); this module
validates, shapes the inputs and hands out views of the kernel's output block. Arrays may carry
any leading batch axes (they broadcast as numpy's do). C(V_a) V_a + D(V_a) V_a is
autopilot/vehicle/kernels.py's ``hydrodynamic`` for a ``VehicleModel``; for any other model
(an object with ``inertia`` and ``hydrodynamic_force(nu)``) the wrapper calls that method and
the kernel takes the force as an input.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.control import law_kernels as lk
from autopilot.control._checks import (
    KernelParameter,
    check_batch_shape,
    check_dt,
    check_estimate,
    finite_array,
    positive_vector,
)
from autopilot.control.kinematic import KinematicOutput, kernel_block
from autopilot.state import Estimate
from autopilot.vehicle.kernels import N_PARAMS, model_params
from autopilot.vehicle.model import VehicleModel

Array = NDArray[np.float64]

ACCEL_SOURCES = ("estimate", "model", "filtered")
ANTI_WINDUP_MODES = ("conditional", "off")

_INTERNAL_ROWS = (("S", lk.S), ("e_vel", lk.E_VEL), ("e_vel_dot", lk.E_VEL_DOT),
                  ("integral", lk.INTEGRAL), ("tau_eq", lk.TAU_EQ), ("tau_raw", lk.TAU_RAW),
                  # tau_raw's terms (docs/smoothness.md): tau_eq written out in V_c_dot, V_a_dot,
                  # e and C + D, then the switching term; they sum to tau_raw.
                  ("tau_ff", lk.TAU_FF), ("tau_accel", lk.TAU_ACCEL), ("tau_e", lk.TAU_E),
                  ("tau_hydro", lk.TAU_HYDRO), ("tau_switch", lk.TAU_SWITCH))


class SlidingModeBase:
    """Common part of the three laws: errors, integral with anti-windup, tau_eq, soft start.

    ``model`` gives M and C(V)V + D(V)V; ``Gamma`` (1/s) and ``k_s`` (1/s) are per-axis (scalar
    broadcast). A subclass names its switching term (``_kind``, law_kernels' SMC / SAT / BSMC)
    and its gains (``_switching_gains``). No defaults: the paper's values are
    config/controller.yaml's (``registry.build_controller``).
    """

    name = "SM"
    _kind = lk.SMC
    _internal_rows: tuple[tuple[str, int], ...] = _INTERNAL_ROWS

    def __init__(self, model: VehicleModel, Gamma: object, k_s: object, *,
                 soft_start_sigma: float, accel_source: str, accel_time_constant: float,
                 anti_windup: str, anti_windup_tolerance: float) -> None:
        self.model = model
        self.Gamma = positive_vector("Gamma", Gamma)
        self.k_s = positive_vector("k_s", k_s)
        self._dp = np.zeros(lk.N_DP)
        self.soft_start_sigma = soft_start_sigma
        self.accel_source = accel_source      # validated by the property setter
        self.accel_time_constant = accel_time_constant
        self.anti_windup = anti_windup        # validated by the property setter
        self.anti_windup_tolerance = anti_windup_tolerance
        # Per-axis constants, computed once as numpy vectors (the values the kernel reads).
        self._M = np.array(model.inertia, dtype=float)
        self._two_gamma = 2.0 * self.Gamma
        self._gamma_sq = self.Gamma * self.Gamma
        self._eq_gain = self.k_s / (2.0 * self.Gamma)
        self._half_gamma = 0.5 * self.Gamma
        # tau_eq = M (1 + g) V_c_dot - M g V_a_dot + M Gamma / 2 e + C + D, g = k_s / (2 Gamma)
        self._ff_gain = self._M * (1.0 + self._eq_gain)
        self._accel_gain = -self._M * self._eq_gain
        self._e_gain = self._M * self._half_gamma
        # A plain VehicleModel's C + D is the kernel's own; any other model's is computed here.
        self._python_hydro = type(model) is not VehicleModel
        dp = self._dp
        if self._python_hydro:
            dp[:3] = self._M
        else:
            dp[:N_PARAMS] = model_params(model)
        for offset, value in ((lk.DP_M, self._M), (lk.DP_TWO_GAMMA, self._two_gamma),
                              (lk.DP_GAMMA_SQ, self._gamma_sq), (lk.DP_EQ_GAIN, self._eq_gain),
                              (lk.DP_HALF_GAMMA, self._half_gamma), (lk.DP_FF, self._ff_gain),
                              (lk.DP_ACCEL, self._accel_gain), (lk.DP_E_GAIN, self._e_gain),
                              *zip((lk.DP_SW1, lk.DP_SW2, lk.DP_SW3), self._switching_gains(),
                                   strict=True)):
            dp[offset:offset + 3] = value
        dp[lk.DP_KIND] = self._kind
        self.reset()

    def _switching_gains(self) -> tuple[Array, Array, Array]:
        """The switching term's three per-axis gains (law_kernels' DP_SW1..3)."""
        raise NotImplementedError

    # -- options, validated and written to the kernel's parameters ------------------------------
    soft_start_sigma = KernelParameter("_dp", lk.DP_SIGMA, "The soft start's time constant sigma (s); 0 "
                                       "switches it off.", allow_zero=True, unit=" s")
    accel_time_constant = KernelParameter("_dp", lk.DP_ACCEL_TC,
                                          'Time constant (s) of the ``"filtered"`` acceleration.', unit=" s")
    anti_windup_tolerance = KernelParameter(
        "_dp", lk.DP_TOLERANCE, "The relative shortfall (of 1 + |command|) beyond which an axis "
        "counts as saturated.", allow_zero=True)

    @property
    def accel_source(self) -> str:
        """How V_a_dot is obtained: ``"estimate"``, ``"model"`` or ``"filtered"`` (module docstring)."""
        return self._accel_source

    @accel_source.setter
    def accel_source(self, source: str) -> None:
        if source not in ACCEL_SOURCES:  # a tuple: an unhashable value gets this error too
            raise ValueError(f"accel_source must be one of {', '.join(ACCEL_SOURCES)}; got {source!r}")
        self._accel_source = source
        self._dp[lk.DP_ACCEL_SOURCE] = ACCEL_SOURCES.index(source)  # law_kernels' ACCEL_*
        self._uses_estimated_acceleration = source == "estimate"

    @property
    def uses_estimated_acceleration(self) -> bool:
        """True when the step reads ``estimate.nu_dot`` (``accel_source == "estimate"``), so it
        must be checked finite."""
        return self._uses_estimated_acceleration

    @property
    def anti_windup(self) -> str:
        """The integral's anti-windup: ``"conditional"`` or ``"off"`` (module docstring)."""
        return self._anti_windup

    @anti_windup.setter
    def anti_windup(self, mode: str) -> None:
        if mode not in ANTI_WINDUP_MODES:
            raise ValueError(f"anti_windup must be one of {', '.join(ANTI_WINDUP_MODES)}; got {mode!r}")
        self._anti_windup = mode
        self._dp[lk.DP_CONDITIONAL] = 1.0 if mode == "conditional" else 0.0

    # -- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state of a fresh object: the next step is the first after engage."""
        self._shape: tuple[int, ...] | None = None
        self._state: Array | None = None  # (5 N, 3): integral, tau, previous nu, accel, L_4
        self._elapsed = 0.0
        self._accel_memory = False  # the state holds a filtered V_a_dot (last step "filtered")

    @property
    def elapsed(self) -> float:
        """Time since engage (s): the sum of the dt of the steps since reset()."""
        return self._elapsed

    def _old_state(self, n: int) -> Array:
        """The state the kernel reads (zeros at engage, with F_STARTED unset)."""
        return np.zeros((lk.N_DYN_STATE * n, 3)) if self._state is None else self._state

    def _flags(self, nu_dot: object, achieved: object, hydro: object) -> int:
        flags = 0 if self._state is None else lk.F_STARTED
        if self._accel_memory:
            flags |= lk.F_ACCEL
        if nu_dot is not None:
            flags |= lk.F_NU_DOT
        if achieved is not None:
            flags |= lk.F_ACHIEVED
        if hydro is not None:
            flags |= lk.F_HYDRO
        return flags

    def _hydro(self, nu: ArrayLike) -> Array | None:
        """C(nu) nu + D(nu) nu of a model other than ``VehicleModel`` (None: the kernel's)."""
        if not self._python_hydro:
            return None
        force: Array = np.asarray(self.model.hydrodynamic_force(np.asarray(nu, dtype=float)),
                                  dtype=float)
        return force

    def _commit(self, shape: tuple[int, ...], kernel_block: Array, n: int, elapsed: float) -> None:
        """Keep the state the kernel wrote into ``kernel_block`` of ``n`` vehicles (rows never
        handed out) for the batch shape ``shape``, ``elapsed`` s after engage."""
        self._shape = shape
        self._commit_state(kernel_block[lk.DYN_STATE * n:(lk.DYN_STATE + lk.N_DYN_STATE) * n], elapsed)

    def _commit_state(self, state: Array, elapsed: float) -> None:
        """Keep ``state``, the rows DYN_STATE of a step's kernel block, as the law's state
        ``elapsed`` s after engage (the batch shape unchanged)."""
        self._state = state
        self._elapsed = elapsed
        self._accel_memory = self._accel_source == "filtered"

    def step(self, estimate: Estimate, velocity_cmd: KinematicOutput, dt: float,
             achieved_tau: ArrayLike | None = None) -> tuple[Array, dict[str, Array]]:
        """The body wrench tau (N, N, N m), soft-started, for the estimate and the kinematic
        command; ``achieved_tau`` is what the allocator achieved for the previous command
        (anti-windup). Returns ``(tau, internals)``; NaN/inf input raises NonFiniteInputError
        before any state changes."""
        dt = check_dt(dt)
        self._check(estimate, velocity_cmd, achieved_tau)
        tau, internals, commit = self.compute(estimate, velocity_cmd, dt, achieved_tau)
        commit()
        return tau, internals

    def _check(self, estimate: Estimate, velocity_cmd: KinematicOutput,
               achieved_tau: ArrayLike | None) -> None:
        check_estimate(estimate, with_acceleration=self._uses_estimated_acceleration)
        finite_array("velocity_cmd.velocity", velocity_cmd.velocity)
        finite_array("velocity_cmd.velocity_dot", velocity_cmd.velocity_dot)
        if achieved_tau is not None:
            finite_array("achieved_tau", achieved_tau)

    def compute(self, estimate: Estimate, velocity_cmd: KinematicOutput, dt: float,
                achieved_tau: ArrayLike | None = None
                ) -> tuple[Array, dict[str, Array], Callable[[], None]]:
        """The step without input checks and without touching state: ``(tau, internals, commit)``.
        The law is ``law_kernels.dynamic_step``."""
        nu_dot = estimate.nu_dot if self._uses_estimated_acceleration else None
        hydro = self._hydro(estimate.nu)
        prepared = lk.flat_inputs((estimate.nu, velocity_cmd.velocity, velocity_cmd.velocity_dot,
                                   nu_dot, achieved_tau, hydro))
        if prepared is None:  # a vector without a trailing axis of 3: the checks name it
            self._check(estimate, velocity_cmd, achieved_tau)
            raise ValueError("the dynamic law's inputs must have a trailing axis of 3")
        lead, (nu, vc, vc_dot, nu_dot_f, achieved, hydro_f) = prepared
        shape = (*lead, 3)
        check_batch_shape(self.name, self._shape, shape)
        block, kblock, n = kernel_block(lead)
        elapsed = dt if self._state is None else self._elapsed + dt
        lk.call(lk.dynamic_step, (self._dp, nu, vc, vc_dot, nu_dot_f, achieved, hydro_f,
                                  self._flags(nu_dot, achieved_tau, hydro), float(dt), elapsed,
                                  self._old_state(n), kblock))
        internals = {key: block[row] for key, row in self._internal_rows}

        def commit() -> None:
            self._commit(shape, kblock, n, elapsed)

        return block[lk.TAU], internals, commit


class SlidingModeSgn(SlidingModeBase):
    """SMC, paper eq. chat (printed 21): ``tau = tau_eq + k sgn(S)``, k per axis (N, N, N m). Chatters."""

    name = "SMC"
    _kind = lk.SMC

    def __init__(self, model: VehicleModel, Gamma: object, k_s: object, k: object,
                 **options: Any) -> None:
        self.k = positive_vector("k", k)
        super().__init__(model, Gamma, k_s, **options)

    def _switching_gains(self) -> tuple[Array, Array, Array]:
        return self.k, np.zeros(3), np.zeros(3)


class SlidingModeSat(SlidingModeBase):
    """SAT, paper eq. sat (printed 22): ``tau = tau_eq + clip(k_sat S, -limit, limit)``; k_sat per
    axis (the paper's second "k_s", renamed; docs/control-law.md), ``limit`` = B_4 = D_4 (N, N, N m)."""

    name = "SAT"
    _kind = lk.SAT

    def __init__(self, model: VehicleModel, Gamma: object, k_s: object, k_sat: object,
                 limit: object, **options: Any) -> None:
        self.k_sat = positive_vector("k_sat", k_sat)
        self.limit = positive_vector("limit", limit)
        self._lower = -self.limit
        super().__init__(model, Gamma, k_s, **options)

    def _switching_gains(self) -> tuple[Array, Array, Array]:
        return self.k_sat, self._lower, self.limit


class BioinspiredSlidingMode(SlidingModeBase):
    """BSMC, paper eq. 18 (printed 23): ``tau = tau_eq + L_4``, L_4 a shunting model (eq. 7) driven by S and
    stepped exactly over dt with the current S held; L_4 in (-D_4, B_4) (N, N, N m), A_4 in 1/s."""

    name = "BSMC"
    _kind = lk.BSMC
    _internal_rows = (*_INTERNAL_ROWS, ("L_dyn", lk.L_DYN))

    def __init__(self, model: VehicleModel, Gamma: object, k_s: object, A: object, B: object,
                 D: object, **options: Any) -> None:
        self.A = positive_vector("A", A)
        self.B = positive_vector("B", B)
        self.D = positive_vector("D", D)
        super().__init__(model, Gamma, k_s, **options)

    def _switching_gains(self) -> tuple[Array, Array, Array]:
        return self.A, self.B, self.D
