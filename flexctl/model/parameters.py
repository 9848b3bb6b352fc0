"""Physical parameters of the planar two-link flexible arm.

The defaults are the paper's Table I (Robotica 1999), plus the hub and
joint-2 rotor inertias that the paper lacks but the model needs (with point
masses only the mass matrix is singular at zero deflection; see the model
notes).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Any

from ..errors import ParameterError

__all__ = [
    "ArmParameters",
    "STANDARD_GRAVITY",
    "MASS_MODELS",
    "PLAUSIBLE_RANGE",
    "check_real",
    "check_positive",
    "check_nonnegative",
]


def check_real(name: str, value: Any) -> float:
    """Return ``value`` as a float; :class:`ParameterError` unless a finite real number."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(f"{name} must be a real number; got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise ParameterError(f"{name} must be finite; got a number too large for a float") \
            from None
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite; got {value!r}")
    return value


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` unless it is > 0."""
    value = check_real(name, value)
    if value <= 0.0:
        raise ParameterError(f"{name} must be > 0; got {value!r}")
    return value


def check_nonnegative(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` unless it is >= 0."""
    value = check_real(name, value)
    if value < 0.0:
        raise ParameterError(f"{name} must be >= 0; got {value!r}")
    return value


def _pair(name: str, value: Any, what: str = "link") -> tuple[Any, Any]:
    if isinstance(value, (str, bytes)):
        raise ParameterError(
            f"{name} must be a number or a pair ({what} 1, {what} 2); got {value!r}")
    try:
        items = tuple(value)
    except TypeError:
        return value, value
    if len(items) != 2:
        raise ParameterError(
            f"{name} must be a pair ({what} 1, {what} 2); got {len(items)} values")
    return items[0], items[1]


#: Most elements per link: the explicit path's cost grows with n^3, and modes converge long
#: before (0.18 % first-mode error at 16 elements).
MAX_ELEMENTS = 1000

#: Plausible range of each field in SI units (a zero is allowed where the field may be 0).
#: Values outside are refused: the model is not meant for them, and far outside they
#: overflow. Inside, an ill-conditioned mass matrix is reported by the frequency
#: computations (:class:`~flexctl.errors.ConditioningWarning`).
PLAUSIBLE_RANGE: dict[str, tuple[float, float, str]] = {
    "length": (1e-6, 1e3, "m"),
    "flexural_rigidity": (1e-9, 1e9, "N m^2"),
    "mass_per_length": (1e-12, 1e6, "kg/m"),  # down to the massless-beam limit
    "area": (1e-12, 1e2, "m^2"),
    "joint2_mass": (1e-9, 1e6, "kg"),
    "joint1_mass": (1e-9, 1e6, "kg"),
    "payload_mass": (1e-9, 1e6, "kg"),
    "hub_inertia": (1e-15, 1e6, "kg m^2"),
    "rotor_inertia": (1e-15, 1e6, "kg m^2"),
    "joint_damping": (1e-12, 1e6, "N m s/rad"),
    "structural_damping": (1e-12, 1e2, "s"),
    "joint2_inertia": (1e-15, 1e6, "kg m^2"),
    "payload_inertia": (1e-15, 1e6, "kg m^2"),
    "gravity": (1e-6, 1e3, "m/s^2"),
    "coulomb_friction": (1e-12, 1e6, "N m"),
    "friction_velocity": (1e-9, 1e3, "rad/s"),
}


def _check_range(name: str, value: float) -> None:
    field_name = name.split("[")[0]
    lo, hi, unit = PLAUSIBLE_RANGE[field_name]
    if value != 0.0 and not lo <= value <= hi:
        zero = " (or 0)" if field_name in _ZERO_OK else ""
        raise ParameterError(f"{name} = {value!r} {unit} is outside the plausible range "
                             f"[{lo:g}, {hi:g}] {unit}{zero}")


_ZERO_OK = ("joint2_mass", "joint1_mass", "payload_mass", "joint_damping",
            "structural_damping", "joint2_inertia", "payload_inertia", "gravity",
            "coulomb_friction")

_PAIRS = (
    "length",
    "flexural_rigidity",
    "mass_per_length",
    "n_elements",
    "area",
    "structural_damping",
    "joint_damping",
    "coulomb_friction",
)

#: The discretisations of the links' mass (:attr:`ArmParameters.mass`).
MASS_MODELS = ("lumped", "consistent")

#: Standard gravity in m/s^2, for arms in the vertical plane.
STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class ArmParameters:
    """Parameters of the two-link flexible arm (SI units).

    Pair-valued fields hold ``(link 1, link 2)`` (or ``(joint 1, joint 2)``);
    a single number is accepted for both. Every field must lie in its plausible
    range (:data:`PLAUSIBLE_RANGE`, e.g. 1e-9 to 1e6 kg for masses), or be 0 where
    0 is allowed; anything else is refused with a :class:`ParameterError` naming
    the field and the range.

    Parameters
    ----------
    length : (float, float)
        Link lengths l1, l2 in m. Table I: 0.3 m each.
    flexural_rigidity : (float, float)
        EI of each link in N m^2. Table I: E = 1.3e12 N/m^2, I = 0.3e-12 m^4,
        so EI = 0.39 N m^2.
    mass_per_length : (float, float)
        Linear density rho of each link in kg/m. Table I: 0.1 kg/m.
    n_elements : (int, int)
        Beam elements per link (n, m), each from 1 to 1000. Table I: 4.
    joint2_mass : float
        Point mass of joint 2 (motor), carried by link 1's tip, in kg. Table I: 0.08 kg.
    joint1_mass : float
        Mass of joint 1 in kg (Table I: 0.08 kg). It sits on the fixed axis, so it
        does not enter the dynamics; kept for completeness and reports.
    payload_mass : float
        Point mass at link 2's tip in kg. Table I: 2e-3 kg.
    hub_inertia : float
        J1, inertia turning with the hub angle phi, in kg m^2. Must be > 0.
        Not in the paper; default 1e-4 kg m^2 (a small geared motor).
    rotor_inertia : float
        J2, inertia of joint 2's rotor turning with link 2's root angle beta,
        in kg m^2. Must be > 0. Not in the paper; default 1e-4 kg m^2.
    area : (float, float)
        Cross-section area in m^2 (Table I: 0.127e-4 m^2). Informational only:
        the model neglects axial deformation.
    joint_damping : (float, float)
        Viscous damping of joint 1 (on dphi/dt) and joint 2 (on the motor rate
        dgamma/dt) in N m s/rad. Default 0, as in the paper.
    structural_damping : (float, float)
        Stiffness-proportional damping coefficient of each link in s: the
        damping matrix of link k is ``structural_damping[k] * K_k``. Default 0.
    joint2_inertia : float
        Jh2, rotary inertia of the joint-2 housing (stator) in kg m^2, turning
        with link 1's tip (``phi + s1``, s1 the tip slope). Default 0. When > 0
        the tip slope ``s1`` becomes a coordinate of the model.
    payload_inertia : float
        Jp, rotary inertia of the payload about link 2's tip in kg m^2, turning
        with ``beta + s2``. Default 0. When > 0 link 2's tip slope ``s2`` becomes
        a coordinate.
    gravity : float
        Gravitational acceleration in m/s^2 along -y of the base frame (the arm
        moves in a vertical plane). Default 0: the paper's horizontal arm.
        :data:`STANDARD_GRAVITY` is 9.80665.
    coulomb_friction : (float, float)
        Coulomb friction torque of joint 1 (on dphi/dt) and joint 2 (on the
        motor rate dgamma/dt) in N m, smoothed as
        ``coulomb_friction * tanh(rate / friction_velocity)``. Default 0.
    friction_velocity : float
        Regularisation rate of the Coulomb friction in rad/s (> 0): below it
        the friction torque grows linearly with the rate, with slope
        ``coulomb_friction / friction_velocity`` (the viscous slope a linear
        model sees at rest). Default 0.01 rad/s.
    geometric_stiffening : bool
        Keep the axial shortening of each link from its transverse deflection in
        the kinetic energy, so that the centripetal (centrifugal) axial loads along
        the links stiffen them (``docs/geometric_stiffening.md``). Default
        ``False``: the paper's model, which has the centrifugal softening of a
        spinning link and none of the stiffening, so it diverges once a link spins
        near its first clamped frequency.
    mass : {"lumped", "consistent"}
        How each link's distributed mass is discretised. ``"lumped"`` (default,
        the paper's): point masses at the nodes, frequencies converging as
        ``1/n^2``. ``"consistent"``: the mass of the cubic deflection field
        between the nodes (``docs/modelling.md``), frequencies converging as
        ``1/n^4`` (at 8 elements a link's first clamped frequency is within 1e-5
        of the continuum's, its first two within 1e-4 with a tip mass). It costs a
        dense mass solve per step (O((n + m)^3) instead of O(n + m)); it combines
        with ``geometric_stiffening``.

    Examples
    --------
    The paper's Table I arm on a coarse mesh of 2 elements per link, and a heavier payload:

    >>> p = flexctl.ArmParameters(n_elements=(2, 2))
    >>> p.n_elements, p.length, round(p.flexural_rigidity[0], 3)
    ((2, 2), (0.3, 0.3), 0.39)
    >>> p.replace(payload_mass=0.01).payload_mass
    0.01
    """

    length: tuple[float, float] = (0.3, 0.3)
    flexural_rigidity: tuple[float, float] = (1.3e12 * 0.3e-12, 1.3e12 * 0.3e-12)
    mass_per_length: tuple[float, float] = (0.1, 0.1)
    n_elements: tuple[int, int] = (4, 4)
    joint2_mass: float = 0.08
    joint1_mass: float = 0.08
    payload_mass: float = 2e-3
    hub_inertia: float = 1e-4
    rotor_inertia: float = 1e-4
    area: tuple[float, float] = (0.127e-4, 0.127e-4)
    joint_damping: tuple[float, float] = (0.0, 0.0)
    structural_damping: tuple[float, float] = field(default=(0.0, 0.0))
    joint2_inertia: float = 0.0
    payload_inertia: float = 0.0
    gravity: float = 0.0
    coulomb_friction: tuple[float, float] = (0.0, 0.0)
    friction_velocity: float = 0.01
    geometric_stiffening: bool = False
    mass: str = "lumped"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.mass not in MASS_MODELS:
            raise ParameterError(f"mass must be one of {MASS_MODELS}; got {self.mass!r}")
        if not isinstance(self.geometric_stiffening, bool):
            raise ParameterError("geometric_stiffening must be True or False; got "
                                 f"{self.geometric_stiffening!r}")
        for name in _PAIRS:
            a, b = _pair(name, getattr(self, name),
                         "joint" if name in ("joint_damping", "coulomb_friction") else "link")
            if name == "n_elements":
                vals = []
                for k, v in ((1, a), (2, b)):
                    if isinstance(v, bool) or not isinstance(v, Integral):
                        raise ParameterError(
                            f"n_elements[link {k}] must be an integer >= 1; got {v!r}"
                        )
                    if not 1 <= v <= MAX_ELEMENTS:
                        raise ParameterError(f"n_elements[link {k}] must be from 1 to "
                                             f"{MAX_ELEMENTS}; got {v!r}")
                    vals.append(int(v))
                set_(self, name, tuple(vals))
                continue
            joint = name in ("joint_damping", "coulomb_friction")
            check = check_nonnegative if joint or name == "structural_damping" else (
                check_positive
            )
            label = "joint" if joint else "link"
            set_(self, name, (check(f"{name}[{label} 1]", a), check(f"{name}[{label} 2]", b)))
        for name in ("joint2_mass", "joint1_mass", "payload_mass", "joint2_inertia",
                     "payload_inertia", "gravity"):
            set_(self, name, check_nonnegative(name, getattr(self, name)))
        for name, sym in (("hub_inertia", "J1"), ("rotor_inertia", "J2")):
            value = check_real(name, getattr(self, name))
            if value <= 0.0:
                raise ParameterError(
                    f"{name} ({sym}) must be > 0; got {value!r}. With point masses only the "
                    "mass matrix is singular at zero deflection, so a motor inertia is required"
                )
            set_(self, name, value)
        set_(self, "friction_velocity", check_positive("friction_velocity",
                                                       self.friction_velocity))
        for name in PLAUSIBLE_RANGE:
            value = getattr(self, name)
            if isinstance(value, tuple):
                label = "joint" if name in ("joint_damping", "coulomb_friction") else "link"
                for k, v in enumerate(value, start=1):
                    _check_range(f"{name}[{label} {k}]", v)
            else:
                _check_range(name, value)

    # ------------------------------------------------------------------ helpers
    @property
    def n(self) -> int:
        """Number of elements of link 1."""
        return self.n_elements[0]

    @property
    def m(self) -> int:
        """Number of elements of link 2."""
        return self.n_elements[1]

    def replace(self, **changes: Any) -> ArmParameters:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dictionary of every field (pairs as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArmParameters:
        """Build from a dictionary as written by :meth:`to_dict`; unknown keys are refused."""
        if not isinstance(data, dict):
            raise ParameterError(f"arm parameters must be a mapping; got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ParameterError(
                f"unknown arm parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kwargs)
