"""Thrust allocation with limits: body wrench tau -> per-thruster thrusts, commands and PWM.

tau is the body FRD force/moment the dynamic law outputs (paper eq. 12-18, tau = [X, Y, N] in
N, N, N m); the achieved wrench returned here is what its anti-windup needs (docs/control-law.md).

Unconstrained solution (weighted least-norm; Fossen 2011, §12.3.1, eq. 12.252):

    f* = W^-1 B^T (B W^-1 B^T)^-1 tau,       minimises f^T W f subject to B f = tau

with ``B`` the allocation matrix reduced to the allocation axes (the controlled axes, plus
``heave`` held at the configured command on vehicles with vertical thrusters) and ``W`` a
diagonal matrix of per-thruster weights. When ``f*`` breaks a thruster limit
``-max_reverse <= f_i <= max_forward``:

* ``mode: scale``: the controlled part of the thrust vector is scaled by the largest
  ``s in [0, 1]`` that fits, so the achieved wrench is ``s tau``: same direction, shorter.
* ``mode: bounded``: the bounded least-squares problem ``min ||S (B f - tau)||^2`` subject to the
  limits, solved by :func:`scipy.optimize.lsq_linear` (BVLS), ``S`` = diagonal axis weights.
  The achieved wrench is the closest reachable one, not necessarily parallel to tau.

The achieved wrench is computed from the continuous thrusts; rounding the PWM to whole
microseconds moves a T200's thrust by at most ~0.1 N (steepest slope of the 16 V table,
0.19 N/us), below the accuracy of the data.

The result reports the wrench actually achieved and whether (and on which axis) it falls short,
which the dynamic law's anti-windup uses. ``allocate`` is pure (precomputed pseudo-inverse, no
state, inputs never mutated); a non-finite or mis-shaped wrench gives neutral commands and an
``error`` string, never an exception or a NaN.

The arithmetic of one allocation (``f*``, the scale, the limits, the achieved wrench, the
saturation flags, the thrust curves' inverse and the PWM) is one compiled kernel,
:func:`allocate_kernel` (``autopilot.jit``), on arrays precomputed when the allocator is built;
``allocate`` only checks the shape, calls it and packs the result. ``mode: bounded`` runs the
same kernel and, when the limits bind, SciPy's BVLS in Python, then :func:`finish_kernel`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.allocation.curves import curve_command
from autopilot.allocation.geometry import (
    AXES,
    PLANAR_AXES,
    ThrusterLayout,
    axis_index,
    check_reachable,
    load_layout,
)
from autopilot.ardusub.rc import PWM_NEUTRAL, PWM_PER_UNIT
from autopilot.config import ConfigError, Section, config_file, load_yaml
from autopilot.jit import jit

Array = NDArray[np.float64]

MODES = ("scale", "bounded")
_FEAS_TOL = 1e-9  # N: slack on the limits before a solution counts as infeasible
_REG = 1e-12  # bounded mode: tiny least-norm tie-break (relative), keeps BVLS from wasting thrust

# allocate_kernel's status codes
FEASIBLE = 0     # f* within the limits (tolerance _FEAS_TOL): no limit changed it
SCALED = 1       # scale mode: f* broke a limit, scaled down (direction kept)
NON_FINITE = 2   # the wrench has a NaN or an infinity: nothing computed
NEEDS_BOUNDED = 3  # bounded mode: f* broke a limit, BVLS must solve (then finish_kernel)

# The allocator's kernel table ``A``: one row per thruster, columns
#   [f_held, lo, hi, MOT_n_DIRECTION | P row (k) | B_c column (k) | B6 column (6) | curve row]
# (N; P the weighted pseudo-inverse for the k controlled axes, B_c their rows of the wrench matrix
# B6, the curve row of autopilot.allocation.curves): one array, so one argument to pass.
_HELD, _LO, _HI, _DIR = range(4)
_P = 4


@jit
def fit_scale(base: Array, direction: Array, lo: Array, hi: Array) -> float:
    """Largest s in [0, 1] with ``lo <= base + s direction <= hi`` (N, per thruster; ``base``
    assumed feasible): the direction-preserving scale of ``mode: scale``."""
    s = math.inf
    for i in range(base.shape[0]):
        d = direction[i]
        if d != 0.0:
            room = hi[i] - base[i] if d > 0.0 else lo[i] - base[i]
            s = min(s, room / d)
    return max(0.0, min(1.0, s))


@jit
def finish_kernel(tau: Array, A: Array, clip: bool, buf: Array, pwm: NDArray[np.int64],
                  flags: NDArray[np.bool_]) -> None:
    """The rest of an allocation from the thrusts ``f = buf[:n]`` (N): clipped to the limits
    when ``clip``; the achieved wrench ``B_c f`` on the k controlled axes and ``B6 f`` (body FRD,
    N and N m); the saturation flags (axis: ``|wrench - tau| > 1e-9 (1 + |tau|)``; thruster: at a
    limit within ``_FEAS_TOL`` and non-zero); the ESC commands (each curve's inverse times
    MOT_n_DIRECTION) and ``PWM = round(1500 + 400 c)`` (us). ``buf`` = [f (n) | commands (n) |
    wrench (k) | wrench6 (6)], ``flags`` = [axis (k) | thruster (n)]."""
    n = A.shape[0]
    k = tau.shape[0]
    bc = _P + k
    b6 = bc + k
    curve = b6 + 6
    for i in range(n):
        fi = buf[i]
        lo = A[i, _LO]
        hi = A[i, _HI]
        if clip:
            fi = min(max(fi, lo), hi)
            buf[i] = fi
        c = curve_command(A[i, curve:], fi) * A[i, _DIR]
        buf[n + i] = c
        pwm[i] = round(PWM_NEUTRAL + PWM_PER_UNIT * c)
        flags[k + i] = (fi >= hi - _FEAS_TOL or fi <= lo + _FEAS_TOL) and fi != 0.0
    for j in range(k):
        acc = 0.0
        for i in range(n):
            acc += A[i, bc + j] * buf[i]
        buf[2 * n + j] = acc
        flags[j] = abs(acc - tau[j]) > 1e-9 * (1.0 + abs(tau[j]))
    for a in range(6):
        acc = 0.0
        for i in range(n):
            acc += A[i, b6 + a] * buf[i]
        buf[2 * n + k + a] = acc


@jit
def allocate_kernel(tau: Array, A: Array, scale_mode: bool, buf: Array, pwm: NDArray[np.int64],
                    flags: NDArray[np.bool_]) -> tuple[int, float]:
    """One allocation of the body FRD wrench ``tau`` (k,) (module docstring): ``f* = f_held +
    P tau`` (eq. 12.252, ``P`` the weighted pseudo-inverse (n, k)); within the limits (+-
    ``_FEAS_TOL``) it stands, else ``mode: scale`` takes ``f_held + s P tau`` with the largest
    fitting s (:func:`fit_scale`) clipped to the limits, and ``mode: bounded`` returns
    ``NEEDS_BOUNDED`` for the caller's BVLS. Then :func:`finish_kernel`. Returns (status, s)."""
    n = A.shape[0]
    k = tau.shape[0]
    for j in range(k):
        if not math.isfinite(tau[j]):
            return NON_FINITE, 1.0
    fc = buf[n:2 * n]  # the controlled part P tau, kept in the commands' slot until they come
    feasible = True
    for i in range(n):
        acc = 0.0
        for j in range(k):
            acc += A[i, _P + j] * tau[j]
        fc[i] = acc
        fi = A[i, _HELD] + acc
        buf[i] = fi
        if not (fi <= A[i, _HI] + _FEAS_TOL and fi >= A[i, _LO] - _FEAS_TOL):
            feasible = False
    if feasible:
        finish_kernel(tau, A, False, buf, pwm, flags)
        return FEASIBLE, 1.0
    if not scale_mode:
        return NEEDS_BOUNDED, 1.0
    s = fit_scale(A[:, _HELD], fc, A[:, _LO], A[:, _HI])
    for i in range(n):
        buf[i] = A[i, _HELD] + s * fc[i]
    finish_kernel(tau, A, True, buf, pwm, flags)
    return SCALED, s


@dataclass(frozen=True)
class AllocationConfig:
    """Validated contents of ``config/allocation.yaml``.

    ``mode``: ``scale`` or ``bounded``. ``controlled_axes``: the wrench the controller commands,
    in order (default ``[surge, sway, yaw]`` = the paper's tau = [X, Y, N]). ``heave``: body FRD
    Z force (N, positive down) held by the vertical thrusters while the controller flies the
    plane (0 = neutral; must be 0 for a vehicle that cannot heave). ``weights``: per vehicle,
    per thruster cost weight (> 0, default 1; larger = used less). ``axis_weights``: bounded
    mode residual weight per controlled axis (default 1 each; N vs N m trade-off).
    """

    mode: str = "scale"
    controlled_axes: tuple[str, ...] = PLANAR_AXES
    heave: float = 0.0
    weights: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    axis_weights: tuple[float, ...] | None = None
    source: str = "<defaults>"

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, source: str) -> AllocationConfig:
        """Validate a mapping (errors name ``source`` and the key)."""
        root = Section(data, source)
        mode = root.take_str("mode", "scale", choices=MODES)
        axes_raw = root.take_list("controlled_axes", list(PLANAR_AXES))
        axes: list[str] = []
        for i, a in enumerate(axes_raw):
            if not isinstance(a, str) or a not in AXES:
                raise root.error(f"controlled_axes[{i}]", f"expected one of {', '.join(AXES)}; got {a!r}")
            if a in axes:
                raise root.error(f"controlled_axes[{i}]", f"axis {a!r} listed twice")
            axes.append(a)
        if not axes:
            raise root.error("controlled_axes", "expected at least one axis")
        heave = root.take_float("heave", 0.0)
        if "heave" in axes and heave != 0.0:
            raise root.error("heave", "heave is a controlled axis; a held heave command would conflict")
        weights_sec = root.take_section("weights", {})
        weights: dict[str, dict[str, float]] = {}
        vehicles = weights_sec.keys()  # Section is not iterable: keys() is its list of names
        for vehicle in vehicles:
            vsec = weights_sec.take_section(vehicle, {})
            names = vsec.keys()
            weights[vehicle] = {name: vsec.take_float(name, positive=True) for name in names}
            vsec.done()
        weights_sec.done()
        axis_weights = None
        if root.has("axis_weights"):
            axis_weights = root.take_vector("axis_weights", length=len(axes), positive=True)
        root.done()
        return cls(mode, tuple(axes), heave, weights, axis_weights, source)

    @classmethod
    def load(cls, path: str | Path | None = None) -> AllocationConfig:
        """Read ``path`` (default ``config/allocation.yaml``; defaults if that file is absent)."""
        p = Path(path) if path is not None else config_file("allocation.yaml")
        if path is None and not p.exists():
            return cls()
        return cls.from_mapping(load_yaml(p), str(p))


@dataclass(frozen=True)
class AllocationResult:
    """One allocation (body FRD, SI units). Arrays are read-only.

    ``demanded``/``wrench``: requested and achieved wrench on ``axes`` (N or N m);
    ``wrench6``: achieved full body wrench [X, Y, Z, K, M, N]; ``thrusts`` (N, per thruster,
    positive = forward thrust); ``commands``: normalised ESC commands as wired (curve inverse,
    MOT_n_DIRECTION applied, in [-1, 1]); ``pwm``: integer pulse widths (us, 1100..1900) =
    round(1500 + 400 * commands). ``saturated``: the limits changed the solution;
    ``axis_saturated``: per axis, achieved != demanded; ``thruster_saturated``: at a limit that
    binds (all False when the unconstrained solution was feasible).
    ``scale``: factor applied in scale mode (1 = none). ``error``: why the result is neutral.
    """

    axes: tuple[str, ...]
    demanded: Array
    wrench: Array
    wrench6: Array
    thrusts: Array
    commands: Array
    pwm: NDArray[np.int64]
    saturated: bool
    axis_saturated: NDArray[np.bool_]
    thruster_saturated: NDArray[np.bool_]
    scale: float = 1.0
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True unless the demand was refused (then the result is neutral and ``error`` says why)."""
        return self.error is None

    @classmethod
    def _of(cls, axes: tuple[str, ...], demanded: Array, wrench: Array, wrench6: Array, thrusts: Array,
            commands: Array, pwm: NDArray[np.int64], saturated: bool, axis_saturated: NDArray[np.bool_],
            thruster_saturated: NDArray[np.bool_], scale: float) -> AllocationResult:
        """The result from already checked values, without the frozen ``__init__``'s per-field
        ``object.__setattr__`` (a third of an allocation's Python time): the hot path's constructor."""
        r = object.__new__(cls)
        r.__dict__.update(axes=axes, demanded=demanded, wrench=wrench, wrench6=wrench6, thrusts=thrusts,
                          commands=commands, pwm=pwm, saturated=saturated, axis_saturated=axis_saturated,
                          thruster_saturated=thruster_saturated, scale=scale, error=None)
        return r


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class Allocator:
    """Maps the controller's wrench to thruster setpoints for one vehicle (see module docstring).

    Construct with :func:`load_allocator` or from a :class:`ThrusterLayout` and an
    :class:`AllocationConfig`; everything that does not depend on tau is precomputed here.
    """

    def __init__(self, layout: ThrusterLayout, config: AllocationConfig | None = None) -> None:
        cfg = config if config is not None else AllocationConfig()
        self.layout = layout
        self.config = cfg
        if cfg.mode not in MODES:  # from_mapping checks it too; a directly built config may not
            raise ConfigError(cfg.source, "mode", f"expected one of {', '.join(MODES)}; got {cfg.mode!r}")
        self.axes: tuple[str, ...] = tuple(cfg.controlled_axes)
        check_reachable(layout, self.axes)
        B6 = layout.wrench_matrix()
        heave_row = B6[axis_index("heave")]
        can_heave = bool(np.any(np.abs(heave_row) > 1e-9))
        self.held_axes: tuple[str, ...] = ()
        held_targets: list[float] = []
        if "heave" not in self.axes and can_heave:
            self.held_axes = ("heave",)
            held_targets = [cfg.heave]
            check_reachable(layout, self.axes + self.held_axes)
        elif cfg.heave != 0.0 and "heave" not in self.axes:
            raise ConfigError(cfg.source, "heave", f"vehicle {layout.vehicle!r} has no thruster that "
                                                   f"produces heave; the held heave must be 0")
        all_axes = self.axes + self.held_axes
        weights = cfg.weights.get(layout.vehicle, {})
        unknown = sorted(set(weights) - set(layout.names))
        if unknown:
            raise ConfigError(cfg.source, f"weights.{layout.vehicle}.{unknown[0]}",
                              f"no such thruster; thrusters of {layout.vehicle}: {', '.join(layout.names)}")
        w = np.array([weights.get(n, 1.0) for n in layout.names])
        B = B6[[axis_index(a) for a in all_axes]]
        Winv = np.diag(1.0 / w)
        P = Winv @ B.T @ np.linalg.inv(B @ Winv @ B.T)
        k = len(self.axes)
        self._B6 = B6
        self._B = B
        self._Bc: Array = B[:k]
        self._Pc: Array = np.ascontiguousarray(P[:, :k])
        self._lo = layout.lower
        self._hi = layout.upper
        self._lo_tol = self._lo - _FEAS_TOL
        self._hi_tol = self._hi + _FEAS_TOL
        held = P[:, k:] @ np.asarray(held_targets, dtype=float) if held_targets else np.zeros(B.shape[1])
        lo, hi = np.array(self._lo, dtype=float), np.array(self._hi, dtype=float)
        s_held = fit_scale(np.zeros_like(held), np.ascontiguousarray(held, dtype=float), lo, hi)
        self._f_held = held * s_held
        self._target_held = np.asarray(held_targets, dtype=float) * s_held
        self._held_short = s_held < 1.0
        sw = np.ones(len(all_axes))
        if cfg.axis_weights is not None:
            sw[:k] = cfg.axis_weights
        self._S = sw
        self._reg = math.sqrt(_REG) * float(np.abs(B).max()) * np.sqrt(w)
        self._no_axis_saturated = _frozen(np.zeros(k, dtype=bool))
        self._no_thruster_saturated = _frozen(np.zeros(B.shape[1], dtype=bool))
        # The kernel's arrays, private, writable and C-contiguous (one compiled signature).
        n = B.shape[1]
        self._n = n
        self._shape = (k,)
        self._A = np.ascontiguousarray(np.column_stack([
            self._f_held, lo, hi, layout.motor_directions, self._Pc, self._Bc.T, B6.T, layout.curve_table]),
            dtype=float)
        self._scale_mode = cfg.mode == "scale"
        self._lsq: Any = None
        if not self._scale_mode:  # SciPy (1.5 s to import) only for bounded mode, and at build time
            from scipy.optimize import lsq_linear
            self._lsq = lsq_linear
        self._buf_len = 2 * n + k + 6
        self.allocate(np.zeros(k))  # compile (or load) the kernels now, never inside a cycle
        if not self._scale_mode:
            finish_kernel(np.zeros(k), self._A, True, np.zeros(self._buf_len), np.zeros(n, dtype=np.int64),
                          np.zeros(k + n, dtype=bool))

    # -- public -------------------------------------------------------------------------------

    @property
    def allocation_matrix(self) -> Array:
        """B (k, n) for the controlled axes (a copy), body FRD."""
        B: Array = self._Bc.copy()
        return B

    @property
    def pseudo_inverse(self) -> Array:
        """The weighted pseudo-inverse (n, k) for the controlled axes (a copy)."""
        P: Array = self._Pc.copy()
        return P

    def allocate(self, tau: ArrayLike) -> AllocationResult:
        """Thruster setpoints for the body FRD wrench ``tau`` on :attr:`axes` (N, N m).

        ``tau`` has shape (k,) (k = number of controlled axes). The configured heave is held on
        vehicles with vertical thrusters. Zero wrench gives exactly neutral commands (PWM 1500).
        """
        try:
            t = np.array(tau, dtype=float)  # the demand's own copy (C-contiguous, writable)
        except (TypeError, ValueError):
            return self._neutral_result("wrench is not an array of numbers")
        if t.shape != self._shape:
            return self._neutral_result(f"wrench must have shape ({len(self.axes)},), got {t.shape}")
        n, k = self._n, self._shape[0]
        buf = np.empty(self._buf_len)
        pwm = np.empty(n, dtype=np.int64)
        flags = np.empty(k + n, dtype=np.bool_)
        status, scale = allocate_kernel(t, self._A, self._scale_mode, buf, pwm, flags)
        if status == NON_FINITE:
            return self._neutral_result("non-finite wrench")
        if status == NEEDS_BOUNDED:
            buf[:n] = self._bounded(t)
            finish_kernel(t, self._A, True, buf, pwm, flags)
        saturated = status != FEASIBLE or self._held_short
        for a in (t, buf, pwm, flags):  # every result array is a read-only view of these
            a.setflags(write=False)
        if saturated:
            axis_sat, thr_sat = flags[:k], flags[k:]
        else:  # read-only and shared, as every result array is read-only
            axis_sat, thr_sat = self._no_axis_saturated, self._no_thruster_saturated
        w = 2 * n
        return AllocationResult._of(self.axes, t, buf[w:w + k], buf[w + k:], buf[:n], buf[n:w], pwm,
                                    bool(saturated), axis_sat, thr_sat, float(scale))

    # -- internals ----------------------------------------------------------------------------

    def _bounded(self, tau: Array) -> Array:
        """Bounded least squares on all allocation axes (controlled + held), BVLS."""
        target = np.concatenate([tau, self._target_held])
        A = np.vstack([self._S[:, None] * self._B, np.diag(self._reg)])
        b = np.concatenate([self._S * target, np.zeros(self._B.shape[1])])
        sol = self._lsq(A, b, bounds=(self._lo, self._hi), method="bvls")
        return np.asarray(sol.x, dtype=float)

    def _neutral_result(self, error: str) -> AllocationResult:
        n, k = len(self.layout.thrusters), len(self.axes)
        d = np.zeros(k)  # a bad demand is not echoed: every output array stays finite
        zeros_n = np.zeros(n)
        return AllocationResult(
            self.axes, _frozen(d), _frozen(np.zeros(k)), _frozen(np.zeros(6)), _frozen(zeros_n.copy()),
            _frozen(zeros_n.copy()), _frozen(np.full(n, PWM_NEUTRAL, dtype=np.int64)), bool(error),
            _frozen(np.full(k, bool(error))), _frozen(np.zeros(n, dtype=bool)), 1.0, error or None)


def load_allocator(vehicle_name: str, config: AllocationConfig | None = None) -> Allocator:
    """Allocator for a bundled vehicle; ``config`` defaults to ``config/allocation.yaml``."""
    return Allocator(load_layout(vehicle_name), config if config is not None else AllocationConfig.load())

