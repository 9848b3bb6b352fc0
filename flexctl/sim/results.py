"""What a closed-loop run is given and what it returns, shared by every simulation path.

:func:`check_run` validates the arguments of a run once for both the scipy
path (:mod:`flexctl.simulation`) and the compiled one (:mod:`flexctl.fast`);
:class:`SimulationResult` is what both return.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from numbers import Integral
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import check_positive
from .controllers import Controller, as_pair
from .maneuver import Maneuver

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "SimulationResult", "RunArguments", "check_run", "signal_unit", "validity_warnings",
    "MAX_OUTPUT_POINTS", "MAX_SAMPLES", "SMALL_DEFLECTION_LIMIT", "SPIN_RATE_FRACTION",
]

#: Largest output grid a run returns (t_final / dt_out).
MAX_OUTPUT_POINTS = 10_000_000
#: Largest number of controller samples a sampled run simulates (t_final / sample_time).
MAX_SAMPLES = 10_000_000
#: Most memory the output arrays of one run may take, in bytes (states, controller
#: states and torques on the output grid, with the solver's working copies).
MAX_OUTPUT_BYTES = 2 * 1024**3
#: Default budget of right-hand-side evaluations per run: every run ends.
MAX_NFEV = 100_000_000
#: Smallest integration step in s. The stiffest mesh allowed (1000 elements per link)
#: needs steps of about 1e-8 s, so a step below this means a diverging state.
MIN_STEP = 1e-12
#: Largest elastic deflection the model is trusted for, as a fraction of the link length.
#: The FEM links are linear Euler-Bernoulli beams whose nodes move transversely to the
#: undeformed link (small slopes; no axial shortening unless ``geometric_stiffening``).
#: At a tenth of the length a tip-loaded cantilever's tip slope is 0.15 rad (1.5 times
#: deflection / length; a clamped root has none) and its tip shortens by 0.6 % of the
#: length (``delta / L = 0.6 (w / L)^2``); such neglected geometric terms grow with the
#: square of the deflection. The missing stiffening of the paper's model is another
#: matter: it grows with the deflection times the square of the spin rate, and this limit
#: cannot catch it (:data:`SPIN_RATE_FRACTION` does). (The paper's step maneuver bends
#: link 1 by about 17 %.)
SMALL_DEFLECTION_LIMIT = 0.1
#: Without geometric stiffening, a link turning at more than this fraction of its first
#: clamped frequency is flagged: the model softens it as ``sqrt(w1^2 - rate^2)`` and
#: diverges at ``rate = w1``, while a real link is stiffened by its tension.
SPIN_RATE_FRACTION = 0.7


def _when(t: np.ndarray | None, i: int) -> str:
    return f"sample {i}" if t is None else f"t = {float(t[i]):.4g} s"


def _first_clamped_rad_s(arm: FlexibleArm, link: int, bound: float) -> float:
    """Link ``link``'s first clamped frequency in rad/s, or ``inf`` when Dunkerley's lower
    bound already exceeds ``bound`` (rad/s) (no eigenproblem for the common slow run)."""
    p = arm.params
    length, ei, rho = (v[link - 1] for v in (p.length, p.flexural_rigidity, p.mass_per_length))
    ne = p.n_elements[link - 1]
    x = length * np.arange(1, ne + 1) / ne
    masses = np.full(ne, rho * length / ne)
    if link == 1:
        m_tip = p.joint2_mass + p.mass_per_length[1] * p.length[1] + p.payload_mass
        j_tip = (p.joint2_inertia + p.rotor_inertia + p.mass_per_length[1] * p.length[1] ** 3 / 3
                 + p.payload_mass * p.length[1] ** 2 + p.payload_inertia)
    else:
        m_tip, j_tip = p.payload_mass, p.payload_inertia
    masses[-1] = rho * length / (2 * ne) + m_tip
    # Dunkerley: 1 / w1^2 <= sum of m_i F_ii (+ J over the tip's rotational stiffness)
    flex = masses @ (x**3 / (3 * ei)) + j_tip * length / ei
    if 1.0 / np.sqrt(flex) > bound:
        return float("inf")
    return 2 * np.pi * float(arm.clamped_link_frequencies(link, 1)[0])


def validity_warnings(arm: FlexibleArm, x: np.ndarray, t: np.ndarray | None = None
                      ) -> tuple[str, ...]:
    """Sentences for every way a time history leaves the model's range of validity.

    Two checks, each saying when the limit was first crossed and where the largest
    excursion was: the elastic deflection of each link against
    :data:`SMALL_DEFLECTION_LIMIT` times its length, and, without
    ``geometric_stiffening``, each link's rate (``dphi``, ``dbeta``) against
    :data:`SPIN_RATE_FRACTION` of its first clamped frequency.

    Parameters
    ----------
    arm : FlexibleArm
    x : ndarray, shape (N, n_x)
        States ordered as ``arm.state_names``.
    t : ndarray, shape (N,), optional
        Times in s, to say when (otherwise the sample index).

    Returns
    -------
    tuple of str
        Empty when the run stays in range.
    """
    x = np.asarray(x, dtype=float)
    out = []
    if x.size and not np.all(np.isfinite(x)):
        out.append("the state is not finite (nan or inf) somewhere in the run")
    for link, cols, length in ((1, slice(0, arm.n), arm.l1),
                               (2, slice(arm.n, arm.n + arm.m), arm.l2)):
        u = np.abs(x[:, cols])
        peak = float(np.nanmax(u)) if u.size else 0.0
        limit = SMALL_DEFLECTION_LIMIT * length
        if peak > limit:
            i_t, i_node = np.unravel_index(int(np.nanargmax(u)), u.shape)
            worst = np.max(np.where(np.isnan(u), -np.inf, u), axis=1)  # NaN rows: no sample
            over = np.nonzero(worst > limit)[0][0]
            first_node = int(np.argmax(np.where(np.isnan(u[over]), -np.inf, u[over]))) + 1
            out.append(f"link {link} deflects by {peak:.3g} m ({100 * peak / length:.3g} % of its "
                       f"{length:g} m length, node {i_node + 1}, {_when(t, i_t)}), beyond the "
                       f"small-deflection range of the linear beam model ("
                       f"{100 * SMALL_DEFLECTION_LIMIT:g} % of the length), which it first left "
                       f"at {_when(t, over)} (node {first_node}): its results lose accuracy "
                       "from there on, and far beyond it describe no real arm")
    if not arm.geometric_stiffening and x.size:
        for link, col in ((1, arm.n_q + arm.i_phi), (2, arm.n_q + arm.i_beta)):
            rate = np.abs(x[:, col])
            rate[np.isnan(rate)] = 0.0
            top = float(rate.max())
            if not (top > 0.0 and np.isfinite(top)):
                continue
            w1 = _first_clamped_rad_s(arm, link, top / SPIN_RATE_FRACTION)
            if top > SPIN_RATE_FRACTION * w1:
                i_t = int(np.argmax(rate))
                over = int(np.nonzero(rate > SPIN_RATE_FRACTION * w1)[0][0])
                out.append(f"link {link} turns at up to {top:.3g} rad/s ({_when(t, i_t)}), "
                           f"{top / w1:.2f} of its first clamped frequency {w1:.3g} rad/s, and "
                           f"first above {SPIN_RATE_FRACTION:g} of it at {_when(t, over)}: "
                           "without geometric stiffening the model softens a spinning link "
                           "(sqrt(w1^2 - rate^2)) toward divergence at the clamped frequency; "
                           "geometric_stiffening = true (in the arm file or ArmParameters) adds "
                           "the stiffening of its tension")
    return tuple(out)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time history of a closed-loop simulation.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time in s.
    x : ndarray, shape (N, n_x)
        Plant states, ordered as ``arm.state_names``.
    tau : ndarray, shape (N, 2)
        Applied joint torques (tau1, tau2) in N m (after any torque limit).
    theta_ref : ndarray, shape (N, 2)
        Reference (phi, beta) in rad.
    xc : ndarray, shape (N, n_c)
        Controller internal states (empty for PD and state feedback).
    arm, controller, maneuver
        What was simulated.
    success, status, message, nfev
        The solver's report (``nfev`` summed over sample intervals).
    info : dict
        How the run was made: ``backend`` ("compiled" for the compiled path)
        and ``modes`` (modes kept per link, or None).
    warnings : tuple of str
        Plain sentences for everything that makes the run untrustworthy though
        the solver succeeded: a link deflecting beyond the small-deflection
        range (:data:`SMALL_DEFLECTION_LIMIT` of its length), or spinning near its
        first clamped frequency without geometric stiffening
        (:data:`SPIN_RATE_FRACTION`); each says when it started. Checked on
        construction, so every simulation path reports the same; empty when
        all is well.

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> res = flexctl.simulate(arm, flexctl.PD(), ref, t_final=1.0, dt_out=1e-2)
    >>> res.tau.shape, res.tip.shape, res.to_pandas().shape   # N m; tip (x, y) in m
    ((101, 2), (101, 2), (101, 23))
    >>> m = flexctl.metrics(res, residual_window=0.5)
    >>> print(f"{1e3 * m['peak_tip_deflection_m']:.1f} mm, {m['peak_tau1_Nm']:.3f} N m")
    14.0 mm, 0.153 N m
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    theta_ref: np.ndarray
    xc: np.ndarray
    arm: FlexibleArm
    controller: Controller
    maneuver: Maneuver
    success: bool = True
    status: int = 0
    message: str = ""
    nfev: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        found = validity_warnings(self.arm, self.x, self.t)
        given = tuple(str(w) for w in self.warnings)
        object.__setattr__(self, "warnings", given + tuple(w for w in found if w not in given))

    @property
    def q(self) -> np.ndarray:
        """Generalized coordinates, shape (N, n_q)."""
        return self.x[:, : self.arm.n_q]

    @property
    def dq(self) -> np.ndarray:
        """Generalized rates, shape (N, n_q)."""
        return self.x[:, self.arm.n_q :]

    @property
    def phi(self) -> np.ndarray:
        """Hub angle in rad, shape (N,)."""
        return self.x[:, self.arm.i_phi]

    @property
    def beta(self) -> np.ndarray:
        """Absolute angle of link 2's root tangent in rad, shape (N,)."""
        return self.x[:, self.arm.i_beta]

    @property
    def gamma(self) -> np.ndarray:
        """Joint-2 motor angle in rad, shape (N,)."""
        return self.arm.gamma(self.q, self.tau[:, 1])

    @property
    def tip(self) -> np.ndarray:
        """Tip position in the base frame in m, shape (N, 2)."""
        return self.arm.tip_position(self.q)

    @property
    def joint2(self) -> np.ndarray:
        """Joint-2 position in the base frame in m, shape (N, 2)."""
        return self.arm.joint2_position(self.q)

    @property
    def tip_deflection(self) -> np.ndarray:
        """Tip offset from the rigid arm at the same joint angles in m, shape (N,)."""
        return self.arm.tip_deflection(self.q)

    @property
    def joint2_deflection(self) -> np.ndarray:
        """Deflection of link 1's free end (joint 2), U1_n, in m, shape (N,)."""
        return self.arm.joint2_deflection(self.q)

    def animate(self, **kwargs: Any):
        """The deformed arm over time with its tip path, as an animation.

        Shows inline in Jupyter and saves with ``.save("run.gif")`` (or ``.mp4``);
        see :func:`flexctl.plots.animation.animate_comparison` for the options
        (``scale``, ``fps``, ``speed``, ``max_frames``, ``trace``).

        Returns
        -------
        flexctl.plots.animation.ArmAnimation
        """
        from ..plots.animation import animate

        return animate(self, **kwargs)

    def to_pandas(self, *, units: bool = False) -> pd.DataFrame:
        """Every signal as a column of a DataFrame indexed by time ``t`` (s).

        Parameters
        ----------
        units : bool
            Append each signal's SI unit to its column name (``t_s``,
            ``phi_rad``, ``dU1_1_m_per_s``, ``tau1_Nm``; see :func:`signal_unit`),
            as the command line writes its CSV files.
        """
        import pandas as pd

        cols: dict[str, np.ndarray] = {"t": self.t}
        cols.update({name: self.x[:, k] for k, name in enumerate(self.arm.state_names)})
        cols.update(tau1=self.tau[:, 0], tau2=self.tau[:, 1])
        cols.update(phi_ref=self.theta_ref[:, 0], beta_ref=self.theta_ref[:, 1])
        if self.maneuver is not None:  # the rates a law with a derivative on the reference read
            t = np.asarray(self.t, dtype=float)
            dref = np.asarray(self.maneuver(t)[1], dtype=float).reshape(t.size, 2)
            cols.update(dphi_ref=dref[:, 0], dbeta_ref=dref[:, 1])
        cols.update(gamma=self.gamma, tip_x=self.tip[:, 0], tip_y=self.tip[:, 1])
        cols.update(tip_deflection=self.tip_deflection, joint2_deflection=self.joint2_deflection)
        if units:
            cols = {f"{k}_{signal_unit(k)}": v for k, v in cols.items()}
        return pd.DataFrame(cols).set_index("t_s" if units else "t")


_ANGLES = ("phi", "beta", "gamma", "phi_ref", "beta_ref")
_RATES = ("dphi", "dbeta", "dphi_ref", "dbeta_ref")


def signal_unit(name: str) -> str:
    """SI unit of a signal of :meth:`SimulationResult.to_pandas`, spelt for a column name.

    ``"s"`` for ``t``, ``"rad"`` for angles, ``"rad_per_s"`` for joint rates,
    ``"m"`` for deflections and positions, ``"m_per_s"`` for their rates,
    ``"Nm"`` for torques.
    """
    if name == "t":
        return "s"
    if name in ("tau1", "tau2"):
        return "Nm"
    if name in _ANGLES:
        return "rad"
    if name in _RATES:
        return "rad_per_s"
    if name.startswith(("dU1_", "dU2_")):
        return "m_per_s"
    if name.startswith(("U1_", "U2_")) or name in ("tip_x", "tip_y", "tip_deflection",
                                                    "joint2_deflection"):
        return "m"
    raise ParameterError(f"no unit known for signal {name!r}")


@dataclass(frozen=True, eq=False)
class RunArguments:
    """Validated arguments of a closed-loop run (see :func:`check_run`)."""

    t_out: np.ndarray  #: output grid in s, shape (N,)
    x0: np.ndarray  #: initial plant state, shape (n_x,)
    limit: np.ndarray | None  #: torque limits in N m, shape (2,), or None
    rtol: float
    atol: float
    max_step: float  #: s
    #: whether x0 is the default, the equilibrium at the maneuver's start (not given)
    x0_default: bool = True


def check_run(
    arm: FlexibleArm,
    controller: Controller,
    maneuver: Maneuver,
    t_final: float,
    dt_out: float,
    *,
    rtol: float,
    atol: float,
    max_step: float = np.inf,
    torque_limit: float | tuple[float, float] | None = None,
    x0: np.ndarray | None = None,
    max_nfev: int = MAX_NFEV,
    modes: int | tuple[int, int] | None = None,
) -> RunArguments:
    """Validate the arguments shared by every simulation path; errors name the argument."""
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(controller, Controller):
        raise ParameterError(
            f"controller must be a flexctl Controller; got {type(controller).__name__}"
        )
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    t_final = check_positive("t_final", t_final)
    dt_out = check_positive("dt_out", dt_out)
    rtol, atol = check_positive("rtol", rtol), check_positive("atol", atol)
    if not (isinstance(max_step, (int, float)) and max_step == np.inf):
        max_step = check_positive("max_step", max_step)
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, Integral) or max_nfev < 1:
        raise ParameterError(f"max_nfev must be an integer >= 1; got {max_nfev!r}")
    if torque_limit is not None and (
        isinstance(torque_limit, (bool, str, bytes))
        or any(isinstance(v, (bool, str, bytes)) for v in np.ravel(np.asarray(torque_limit,
                                                                                dtype=object)))
    ):
        raise ParameterError(f"torque_limit must be a number or a pair of numbers in N m; "
                             f"got {torque_limit!r}")
    if arm.g != 0.0 and modes is not None:
        raise ParameterError("modes= reduces the arm in the horizontal plane only; under gravity "
                             "(arm.params.gravity > 0) simulate the full model (modes=None)")
    limit = None if torque_limit is None else as_pair("torque_limit", torque_limit)
    if limit is not None and np.any(limit <= 0):
        raise ParameterError(f"torque_limit must be > 0; got {torque_limit!r}")
    # by default at rest in the static equilibrium of the start pose (undeformed without gravity)
    x0_default = x0 is None
    x0 = arm.equilibrium(maneuver.start).x0.copy() if x0 is None else np.asarray(x0, dtype=float)
    if x0.shape != (arm.n_x,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"x0 must be a finite array of shape ({arm.n_x},); got {x0.shape}")
    if dt_out > t_final:
        raise ParameterError(f"dt_out must be <= t_final ({t_final:g} s); got {dt_out:g}")
    if t_final / dt_out > MAX_OUTPUT_POINTS:
        raise ParameterError(f"t_final / dt_out must be at most {MAX_OUTPUT_POINTS:.0e} output "
                             f"points; got {t_final / dt_out:.3g} (raise dt_out)")
    n_points = t_final / dt_out + 2
    n_bytes = 8 * n_points * (3 * arm.n_x + np.size(controller.initial_state(arm, x0)) + 4)
    if n_bytes > MAX_OUTPUT_BYTES:
        raise ParameterError(
            f"t_final / dt_out = {t_final / dt_out:.3g} output points of {arm.n_x} states need "
            f"about {n_bytes / 1024**3:.3g} GiB; at most {MAX_OUTPUT_BYTES / 1024**3:g} GiB "
            "(raise dt_out)")
    ts = controller.sample_time
    if ts is not None and t_final / ts > MAX_SAMPLES:
        raise ParameterError(f"sample_time {ts:g} s gives {t_final / ts:.3g} samples over "
                             f"t_final; at most {MAX_SAMPLES:.0e} are simulated")
    n_out = int(np.floor(t_final / dt_out + 1e-9)) + 1
    t_out = np.arange(n_out) * dt_out
    if t_final - t_out[-1] > 1e-9 * t_final:  # the grid always ends at t_final itself
        t_out = np.append(t_out, t_final)
    return RunArguments(t_out=t_out, x0=x0, limit=limit, rtol=rtol, atol=atol,
                        max_step=float(max_step), x0_default=x0_default)
