"""The heave channel: the hybrid approach extended to depth (docs/control-law.md, heave channel,
eq. H1-H7), decoupled from the planar channel.

Frames and signs: depth z (m) and heave velocity w (m/s) are NED down; the heave force Z (N) is
body FRD z, positive down. With roll and pitch level (left to the vehicle's passive stability,
docs/control-law.md says where that fails) body z is NED z, so z_dot = w.

Kinematic law (bioinspired backstepping in heave, :class:`HeaveKinematic`): with the depth error
``e_z = z_r - z`` driving a shunting neuron ``L_z`` (eq. 7, stepped exactly by
``autopilot.control.shunting.shunting_exact``, bounded in (-D_z, B_z)),

    w_c = z_r_dot + k_z L_z                                        (H2)
    w_c_dot = z_r_ddot + k_z L_z_dot,  L_z_dot from the ODE at (L_z, e_z)  (H3)

so |w_c - z_r_dot| <= k_z max(B_z, D_z) whatever the depth error (no speed jump at engage).

Dynamic law (bioinspired sliding mode in heave, :class:`HeaveSlidingMode`), on the heave model

    m_z w_dot + d_w w + d_ww |w| w + n_b = Z,  m_z = m - Z_wdot,  n_b = B - W   (H4)

(Fossen 2011 eq. 6.2 and 4.6 for level attitude: the restoring force -(W - B) points up for a
positively buoyant vehicle), with ``e_w = w_c - w``:

    S_w = e_w_dot + 2 Gamma_z e_w + Gamma_z^2 int e_w                             (H5)
    Z_eq = m_z (w_c_dot + k_sz e_w_dot / (2 Gamma_z) + Gamma_z e_w / 2) + d_w w + d_ww |w| w + n_b  (H6)
    Z = (Z_eq + L_w) (1 - exp(-t / sigma)),  L_w the shunting model driven by S_w  (H7)

e_w_dot = w_c_dot - w_dot_a with w_dot_a from the model (H4) and the heave force the actuators
achieved on the previous step (zero at engage), never a difference of measurements. The integral
has the planar law's conditional anti-windup: frozen while the achieved heave force falls short
of the command by more than the tolerance and e_w would wind it further.

``depth-hold`` (ArduSub's ALT_HOLD holds depth; :class:`TargetHold`): ArduSub integrates the
climb rate it is sent into its own depth target z_t and tracks it, so feeding back the vehicle's
depth error through that integrator would close a second loop round ArduSub's (it oscillates).
Instead the law keeps a model of ArduSub's target, integrating the rate ArduSub was really sent
(``achieved_w``) and pulled slowly onto the vehicle's depth (ArduSub tracks its target, so at
rest the two agree; the pull removes what the model misses: ArduSub's leash and surface limits,
a stick mapping off by a little), and steers that *target* onto the reference:

    w_c = z_r_dot + k_t (z_r - z_t),   z_t_dot = w_sent + k_h (z - z_t),  z_t(engage) = z   (H8)

Gains: the ``heave`` section of config/controller.yaml (:func:`heave_settings`; the only place
their defaults are written). Vehicle: ``hydrodynamics_6dof`` of its YAML (:func:`heave_model`).
One vehicle per law (floats, no batch).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from autopilot.config import ConfigError, Section, load_yaml
from autopilot.control.shunting import shunting_derivative, shunting_exact
from autopilot.state import DepthReference, HeaveCommand, NonFiniteInputError

ANTI_WINDUP_MODES = ("conditional", "off")


@dataclass(frozen=True)
class HeaveModel:
    """A vehicle's heave dynamics (eq. H4): ``mass`` m_z = m + added mass (kg), ``linear_damping``
    d_w (N s/m), ``quadratic_damping`` d_ww (N s^2/m^2), ``net_buoyancy`` n_b = B - W (N; > 0
    floats up). ``source`` names where the numbers come from."""

    mass: float
    linear_damping: float
    quadratic_damping: float
    net_buoyancy: float
    source: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0.0):
            raise ValueError(f"heave mass must be a finite number > 0 kg, got {self.mass!r}")
        for name in ("linear_damping", "quadratic_damping"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"heave {name} must be a finite number >= 0, got {v!r}")
        if not math.isfinite(self.net_buoyancy):
            raise ValueError(f"net_buoyancy must be finite (N), got {self.net_buoyancy!r}")

    def hydrostatic_and_damping(self, w: float) -> float:
        """d_w w + d_ww |w| w + n_b (N): the heave force that holds heave velocity w (m/s)."""
        return (self.linear_damping + self.quadratic_damping * abs(w)) * w + self.net_buoyancy

    def acceleration(self, w: float, Z: float) -> float:
        """w_dot (m/s^2, NED down) under heave force Z (N, body FRD z), eq. H4."""
        return (Z - self.hydrostatic_and_damping(w)) / self.mass


def heave_model(vehicle: str) -> HeaveModel:
    """The heave model of a bundled vehicle from its ``hydrodynamics_6dof`` section (mass plus
    -Z_wdot, -Z_w, -Z_w|w|, B - W); a vehicle without that section raises ConfigError."""
    from autopilot.vehicle.model import load_vehicle_6dof

    m6 = load_vehicle_6dof(vehicle)
    return HeaveModel(m6.mass + m6.added_mass[2], m6.linear_damping[2], m6.quadratic_damping[2],
                      m6.net_buoyancy, m6.source)


# ------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class HeaveGains:
    """The heave channel's gains (config/controller.yaml, ``heave``; units there)."""

    k_z: float
    A_z: float
    B_z: float
    D_z: float
    Gamma: float
    k_s: float
    A_w: float
    B_w: float
    D_w: float
    soft_start_sigma: float
    anti_windup: str
    anti_windup_tolerance: float
    k_t: float
    k_h: float


def heave_settings(gains: Mapping[str, Any] | None = None, source: str = "<gains>") -> HeaveGains:
    """The ``heave`` section of a gains mapping laid over the bundled config/controller.yaml's
    (key by key; an unknown or bad key raises ConfigError naming ``source``)."""
    from autopilot.control.registry import _overlay, paper_gains_path

    bundled = load_yaml(paper_gains_path()).get("heave") or {}
    given = (gains or {}).get("heave") if isinstance(gains, Mapping) else None
    if given is not None and not isinstance(given, Mapping):
        raise ConfigError(source, "heave", f"expected a mapping, got {type(given).__name__}")
    root = Section(_overlay(bundled, given or {}), source, "heave")
    kin = root.take_section("kinematic")
    dyn = root.take_section("dynamic")
    hold = root.take_section("depth_hold")
    out = HeaveGains(
        k_z=kin.take_float("k_z", positive=True), A_z=kin.take_float("A", positive=True),
        B_z=kin.take_float("B", positive=True), D_z=kin.take_float("D", positive=True),
        Gamma=dyn.take_float("Gamma", positive=True), k_s=dyn.take_float("k_s", positive=True),
        A_w=dyn.take_float("A", positive=True), B_w=dyn.take_float("B", positive=True),
        D_w=dyn.take_float("D", positive=True),
        soft_start_sigma=dyn.take_float("soft_start_sigma", min=0.0),
        anti_windup=dyn.take_str("anti_windup", choices=ANTI_WINDUP_MODES),
        anti_windup_tolerance=dyn.take_float("anti_windup_tolerance", min=0.0),
        k_t=hold.take_float("k_t", positive=True), k_h=hold.take_float("k_h", positive=True))
    for sec in (kin, dyn, hold, root):
        sec.done()
    return out


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise NonFiniteInputError(f"{name} is not finite: {value!r}")
    return v


# ------------------------------------------------------------------------- kinematic
@dataclass(frozen=True)
class HeaveKinematicOutput:
    """w_c (m/s, NED down), w_c_dot (m/s^2), the depth error e_z (m) and the neuron L_z."""

    w_c: float
    w_c_dot: float
    e_z: float
    L_z: float


class HeaveKinematic:
    """Eq. H2-H3: w_c = z_r_dot + k_z L_z, L_z a shunting neuron (A_z 1/s; B_z, D_z in m) on
    the depth error; ``k_z`` in 1/s."""

    def __init__(self, k_z: float, A: float, B: float, D: float) -> None:
        for name, v in (("k_z", k_z), ("A", A), ("B", B), ("D", D)):
            if not (math.isfinite(float(v)) and float(v) > 0.0):
                raise ValueError(f"heave kinematic {name} must be a finite number > 0, got {v!r}")
        self.k_z, self.A, self.B, self.D = float(k_z), float(A), float(B), float(D)
        self.reset()

    def reset(self) -> None:
        """L_z back to 0: the next step is engage."""
        self.L = 0.0

    def compute(self, z: float, ref: DepthReference, dt: float) -> HeaveKinematicOutput:
        """The step without touching state (``commit`` stores ``L_z``)."""
        e = ref.z - z
        L = shunting_exact(self.L, e, self.A, self.B, self.D, dt)
        L_dot = shunting_derivative(L, e, self.A, self.B, self.D)
        return HeaveKinematicOutput(ref.z_dot + self.k_z * L, ref.z_ddot + self.k_z * L_dot, e, L)

    def commit(self, out: HeaveKinematicOutput) -> None:
        """Keep the neuron of a successful step."""
        self.L = out.L_z


# ------------------------------------------------------------------------- dynamic
class HeaveSlidingMode:
    """Eq. H5-H7: BSMC in heave on ``model``; Gamma, k_s in 1/s; A_w 1/s, B_w, D_w in N; soft
    start ``sigma`` (s, 0 = off); anti-windup ``"conditional"`` | ``"off"`` with its relative
    ``tolerance`` (as the planar law's, autopilot/control/dynamic.py)."""

    def __init__(self, model: HeaveModel, Gamma: float, k_s: float, A: float, B: float, D: float,
                 *, soft_start_sigma: float, anti_windup: str, anti_windup_tolerance: float) -> None:
        for name, v in (("Gamma", Gamma), ("k_s", k_s), ("A", A), ("B", B), ("D", D)):
            if not (math.isfinite(float(v)) and float(v) > 0.0):
                raise ValueError(f"heave dynamic {name} must be a finite number > 0, got {v!r}")
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f"anti_windup must be one of {', '.join(ANTI_WINDUP_MODES)}; "
                             f"got {anti_windup!r}")
        self.model = model
        self.Gamma, self.k_s = float(Gamma), float(k_s)
        self.A, self.B, self.D = float(A), float(B), float(D)
        self.sigma = float(soft_start_sigma)
        self.anti_windup = anti_windup
        self.tolerance = float(anti_windup_tolerance)
        self.reset()

    def reset(self) -> None:
        """Integral, neuron, soft start and previous command back to engage."""
        self.integral = 0.0
        self.L = 0.0
        self.elapsed = 0.0
        self.previous_Z: float | None = None

    def compute(self, w: float, kin: HeaveKinematicOutput, dt: float,
                achieved_Z: float | None
                ) -> tuple[float, dict[str, float], tuple[float, float, float, float]]:
        """(Z, internals, the state to commit) for heave velocity w (m/s) and the kinematic command."""
        e = kin.w_c - w
        applied = achieved_Z if achieved_Z is not None else (self.previous_Z or 0.0)
        w_dot = self.model.acceleration(w, applied)
        e_dot = kin.w_c_dot - w_dot
        increment = e * dt
        if (self.anti_windup == "conditional" and achieved_Z is not None
                and self.previous_Z is not None):
            shortfall = self.previous_Z - achieved_Z
            if abs(shortfall) > self.tolerance * (1.0 + abs(self.previous_Z)) and e * shortfall > 0.0:
                increment = 0.0
        integral = self.integral + increment
        G = self.Gamma
        S = e_dot + 2.0 * G * e + G * G * integral
        Z_eq = (self.model.mass * (kin.w_c_dot + self.k_s * e_dot / (2.0 * G) + 0.5 * G * e)
                + self.model.hydrostatic_and_damping(w))
        L = shunting_exact(self.L, S, self.A, self.B, self.D, dt)
        elapsed = self.elapsed + dt
        raw = Z_eq + L
        Z = raw * (1.0 - math.exp(-elapsed / self.sigma)) if self.sigma > 0.0 else raw
        internals = {"e_w": e, "e_w_dot": e_dot, "S_w": S, "integral_w": integral, "Z_eq": Z_eq,
                     "L_w": L, "Z_raw": raw}
        return Z, internals, (integral, L, elapsed, Z)

    def commit(self, state: tuple[float, float, float, float]) -> None:
        """Keep the state of a successful step."""
        self.integral, self.L, self.elapsed, self.previous_Z = state


class TargetHold:
    """Eq. H8, for ``depth-hold``: the heave velocity to send to a depth-holding ArduSub, from a
    model z_t (m, NED down) of its depth target. ``k_t`` (1/s) steers the target onto the
    reference; ``k_h`` (1/s) pulls the model onto the vehicle's depth (slower than ArduSub's
    own depth loop, so the loop it closes round the vehicle stays slow)."""

    def __init__(self, k_t: float, k_h: float) -> None:
        for name, v in (("k_t", k_t), ("k_h", k_h)):
            if not (math.isfinite(float(v)) and float(v) > 0.0):
                raise ValueError(f"depth-hold {name} must be a finite number > 0, got {v!r}")
        self.k_t, self.k_h = float(k_t), float(k_h)
        self.reset()

    def reset(self) -> None:
        """Forget the target: the next step starts it at the vehicle's depth."""
        self.z_t: float | None = None

    def compute(self, z: float, ref: DepthReference, kin: HeaveKinematicOutput, dt: float,
                achieved_w: float | None) -> tuple[HeaveKinematicOutput, float]:
        """(the kinematic output with w_c of eq. H8, the target to commit)."""
        prior = self.z_t
        z_t = z if prior is None else prior + ((achieved_w or 0.0) + self.k_h * (z - prior)) * dt
        w_c = ref.z_dot + self.k_t * (ref.z - z_t)
        return HeaveKinematicOutput(w_c, ref.z_ddot, kin.e_z, kin.L_z), z_t


class HeaveController:
    """The heave channel: :class:`HeaveKinematic` then :class:`HeaveSlidingMode`, one step per
    control period; state committed only when both succeed (as the planar hybrid law). With
    ``target`` (:class:`TargetHold`, ``depth-hold``) w_c is eq. H8's."""

    name = "BB+BSMC heave"

    def __init__(self, kinematic: HeaveKinematic, dynamic: HeaveSlidingMode,
                 target: TargetHold | None = None) -> None:
        self.kinematic = kinematic
        self.dynamic = dynamic
        self.target = target

    @classmethod
    def build(cls, model: HeaveModel, gains: HeaveGains, *, depth_hold: bool = False) -> HeaveController:
        """The heave channel for ``model`` with ``gains`` (see :func:`heave_settings`); with
        ``depth_hold`` the velocity sent follows eq. H8."""
        return cls(HeaveKinematic(gains.k_z, gains.A_z, gains.B_z, gains.D_z),
                   HeaveSlidingMode(model, gains.Gamma, gains.k_s, gains.A_w, gains.B_w, gains.D_w,
                                    soft_start_sigma=gains.soft_start_sigma,
                                    anti_windup=gains.anti_windup,
                                    anti_windup_tolerance=gains.anti_windup_tolerance),
                   TargetHold(gains.k_t, gains.k_h) if depth_hold else None)

    def reset(self) -> None:
        """Both loops (and the target model) back to engage."""
        self.kinematic.reset()
        self.dynamic.reset()
        if self.target is not None:
            self.target.reset()

    def step(self, z: float, w: float, reference: DepthReference, dt: float,
             achieved_Z: float | None = None, achieved_w: float | None = None) -> HeaveCommand:
        """One period dt (s): depth z (m, NED down), heave velocity w (m/s), the depth reference
        and the heave force achieved for the previous command (N, anti-windup) give the
        :class:`HeaveCommand`; ``achieved_w`` (m/s) is the heave velocity ArduSub was really sent
        last step (``depth-hold``). Non-finite input raises NonFiniteInputError before any state
        changes; dt must be > 0."""
        z, w = _finite("depth z", z), _finite("heave velocity w", w)
        dt = _finite("dt", dt)
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        for name in ("z", "z_dot", "z_ddot"):
            _finite(f"depth reference {name}", getattr(reference, name))
        if achieved_Z is not None:
            achieved_Z = _finite("achieved heave force", achieved_Z)
        if achieved_w is not None:
            achieved_w = _finite("achieved heave velocity", achieved_w)
        neuron = self.kinematic.compute(z, reference, dt)
        kin, z_t = neuron, None
        if self.target is not None:
            kin, z_t = self.target.compute(z, reference, neuron, dt, achieved_w)
        Z, internals, state = self.dynamic.compute(w, kin, dt, achieved_Z)
        self.kinematic.commit(neuron)
        self.dynamic.commit(state)
        if self.target is not None:
            self.target.z_t = z_t
            internals["z_t"] = float(z_t) if z_t is not None else math.nan
        internals.update({"e_z": kin.e_z, "L_z": kin.L_z, "w_c": kin.w_c})
        return HeaveCommand(kin.w_c, kin.w_c_dot, Z, internals)


__all__ = ["HeaveController", "HeaveGains", "HeaveKinematic", "HeaveModel", "HeaveSlidingMode", "TargetHold",
           "heave_model", "heave_settings"]
