"""A time-series record of the arm, and the sampled linear loop it is replayed on.

:class:`Experiment` (a record: time, inputs, readings, the controller and pose of the
run) and :func:`closed_loop_matrix` are shared by calibration (:mod:`flexctl.identify.calibration`,
which re-exports them) and identification (:mod:`flexctl.identify.identification`), with the
sampled-data helpers both use: :func:`zoh`, :func:`dlsim`, :func:`f64` and
:func:`state_feedback_law`. Both of those modules import this one; it imports neither.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize, output_names, zoh
from ..model.parameters import check_positive
from ..sim.controllers import Controller, OpenLoop
from ..sim.maneuver import Maneuver
from .frf import finite_column

__all__ = ["Experiment", "closed_loop_matrix", "state_feedback_law", "zoh", "dlsim", "f64",
           "REFERENCE_COLUMNS"]

#: Reference columns an experiment may carry: (phi_ref, beta_ref) in rad, their rates in rad/s.
REFERENCE_COLUMNS = ("phi_ref", "beta_ref", "dphi_ref", "dbeta_ref")


# ------------------------------------------------------------------ experiment
def _column(source: str, name: str, values: Any, n: int | None) -> np.ndarray:
    return finite_column(source, f"column {name!r}", values, n, per="sample", against="t")


@dataclass(frozen=True, eq=False)
class Experiment:
    """One measured run of the arm: applied torques and sensor readings at a fixed rate.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times in s, uniformly spaced.
    tau : array_like, shape (N, 2)
        Torques (tau1, tau2) actually applied, in N m, held from each sample to the next.
    measurements : mapping of str to array_like, each shape (N,)
        Measured signals named from the output catalogue of
        :mod:`flexctl.model.linearization` (``phi``, ``gamma``, ``tip_y``, ...), SI units.
    sample_time : float, optional
        Sample time in s; by default the spacing of ``t``. Given, it must agree with it.
    pose : (float, float), optional
        (phi, beta) in rad at which the arm rests at ``t[0]``; by default read from the first
        sample of the measured ``phi`` and ``beta`` (or ``gamma`` or ``theta2``), else from
        the reference.
    controller : Controller, optional
        The law that ran the arm in closed loop (:class:`~flexctl.PD`, LQR, or a law with a
        state such as an LQG, re-simulated on the nonlinear arm), or ``None`` (or an
        :class:`~flexctl.OpenLoop`) for an open-loop experiment.
    reference : Maneuver or array_like of shape (N, 2) or (N, 4), optional
        The controller's reference: (phi_ref, beta_ref) in rad and optionally their rates in
        rad/s (zero when absent, as for set-point steps). Required with a controller.
    source : str
        Where the data came from (a file name); errors and reports name it.
    initial_state : mapping of str to float, optional
        The state at ``t[0]`` where it differs from rest at the pose, by the arm's state
        names: joint rates ``dphi``, ``dbeta`` (rad/s), nodal coordinates ``U1_3`` (m or
        rad) and their rates ``dU1_3``. Unnamed states are those of the arm at rest,
        undeformed, at ``pose``; the angles themselves are ``pose``. By default the arm
        starts at rest.

    Examples
    --------
    A closed-loop record, here simulated: the applied torques, the two encoders, and the law
    and reference that ran it:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> res = flexctl.simulate(arm, flexctl.PD(), ref, t_final=1.0, dt_out=1e-2)
    >>> exp = flexctl.Experiment(res.t, res.tau, {"phi": res.phi, "gamma": res.gamma},
    ...                          controller=flexctl.PD(), reference=ref)
    >>> exp.n_samples, exp.outputs, exp.closed_loop, exp.pose, round(exp.sample_time, 6)
    (101, ('phi', 'gamma'), True, (0.0, 0.0), 0.01)
    """

    t: np.ndarray
    tau: np.ndarray
    measurements: Mapping[str, np.ndarray]
    sample_time: float | None = None
    pose: tuple[float, float] | None = None
    controller: Controller | None = None
    reference: Any = None
    source: str = "experiment"
    initial_state: Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        src = str(self.source)
        object.__setattr__(self, "source", src)
        t = _column(src, "t", self.t, None)
        n = t.size
        if n < 3:
            raise ParameterError(f"{src}: column 't' needs at least 3 samples; got {n}")
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise ParameterError(f"{src}: column 't' must increase; row {np.argmax(dt <= 0) + 1}"
                                 " does not")
        step = float(np.median(dt))
        if np.max(np.abs(dt - step)) > 1e-6 * max(step, 1e-300) + 1e-9:
            raise ParameterError(f"{src}: column 't' is not uniformly spaced (spacing "
                                 f"{dt.min():.6g} .. {dt.max():.6g} s)")
        if self.sample_time is None:
            ts = step
        else:
            ts = check_positive("sample_time", self.sample_time)
            if abs(ts - step) > 1e-6 * ts:
                raise ParameterError(f"{src}: sample time {ts:g} s disagrees with column 't' "
                                     f"(spacing {step:g} s)")
        tau = np.asarray(self.tau, dtype=float) if not isinstance(self.tau, np.ndarray) \
            else self.tau
        if tau.shape != (n, 2):
            raise ParameterError(f"{src}: tau must have shape ({n}, 2); got {np.shape(tau)}")
        tau = np.column_stack([_column(src, name, tau[:, k], n)
                               for k, name in enumerate(("tau1", "tau2"))])
        tau.flags.writeable = False
        if not isinstance(self.measurements, Mapping) or not self.measurements:
            raise ParameterError(f"{src}: measurements must map at least one output name "
                                 "to its samples")
        meas = {}
        for name, values in self.measurements.items():
            if not isinstance(name, str):
                raise ParameterError(f"{src}: measurement names must be strings; got {name!r}")
            meas[name] = _column(src, name, values, n)
        if isinstance(self.controller, OpenLoop):  # its torques are the record's input
            object.__setattr__(self, "controller", None)
        if self.controller is not None and not isinstance(self.controller, Controller):
            raise ParameterError(f"{src}: controller must be a flexctl Controller; got "
                                 f"{type(self.controller).__name__}")
        ref = self.reference
        if ref is not None and not isinstance(ref, Maneuver):
            arr = np.asarray(ref, dtype=float)
            if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] not in (2, 4):
                raise ParameterError(f"{src}: reference must be a Maneuver or an array of shape "
                                     f"({n}, 2) or ({n}, 4); got {arr.shape}")
            arr = np.column_stack([_column(src, REFERENCE_COLUMNS[k], arr[:, k], n)
                                   for k in range(arr.shape[1])])
            if arr.shape[1] == 2:
                arr = np.hstack((arr, np.zeros((n, 2))))
            arr.flags.writeable = False
            ref = arr
        if self.controller is not None and ref is None:
            raise ParameterError(f"{src}: a closed-loop experiment needs its reference "
                                 "(columns phi_ref, beta_ref)")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "tau", tau)
        object.__setattr__(self, "measurements", meas)
        object.__setattr__(self, "sample_time", ts)
        object.__setattr__(self, "reference", ref)
        object.__setattr__(self, "pose", self._pose())
        init = self.initial_state
        if init is not None:
            if not isinstance(init, Mapping):
                raise ParameterError(f"{src}: initial_state must map state names to values; "
                                     f"got {type(init).__name__}")
            checked = {}
            for name, value in init.items():
                if name in ("phi", "beta"):
                    raise ParameterError(f"{src}: initial_state names {name!r}; the start "
                                         "angles are the pose")
                try:
                    v = float(value)
                except (TypeError, ValueError) as exc:
                    raise ParameterError(f"{src}: initial_state[{name!r}] must be a number; "
                                         f"got {value!r}") from exc
                if not math.isfinite(v):
                    raise ParameterError(f"{src}: initial_state[{name!r}] must be finite")
                checked[str(name)] = v
            object.__setattr__(self, "initial_state", checked or None)

    def start_state(self, arm: FlexibleArm) -> np.ndarray:
        """The arm's state at ``t[0]``, shape (n_x,): at rest at the pose unless
        :attr:`initial_state` says otherwise."""
        x = arm.pose_state(*self.pose)
        names = arm.coordinate_names + arm.rate_names
        for name, v in (self.initial_state or {}).items():
            if name not in names:
                raise ParameterError(f"{self.source}: initial_state names {name!r}, not a state "
                                     f"of the arm; states: {', '.join(names)}")
            x[names.index(name)] = v
        return x

    def _pose(self) -> tuple[float, float]:
        if self.pose is not None:
            try:
                phi, beta = (float(v) for v in self.pose)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"{self.source}: pose must be (phi, beta) in rad; got "
                                     f"{self.pose!r}") from exc
            if not (math.isfinite(phi) and math.isfinite(beta)):
                raise ParameterError(f"{self.source}: pose must be finite; got {self.pose!r}")
            return phi, beta
        m = self.measurements
        if "phi" in m:
            phi = float(m["phi"][0])
            for name, beta in (("beta", lambda v: v), ("gamma", lambda v: phi + v),
                               ("theta2", lambda v: phi + v)):
                if name in m:
                    return phi, float(beta(m[name][0]))
        if self.reference is not None:
            return tuple(float(v) for v in self.reference_samples()[0, :2])  # type: ignore
        raise ParameterError(f"{self.source}: give pose=(phi, beta); it cannot be read from the "
                             "measured outputs (phi with beta, gamma or theta2) or a reference")

    # ------------------------------------------------------------- views
    @property
    def outputs(self) -> tuple[str, ...]:
        """Names of the measured signals, in order."""
        return tuple(self.measurements)

    @property
    def y(self) -> np.ndarray:
        """Measured signals, shape (N, p), columns as :attr:`outputs`."""
        return np.column_stack([self.measurements[k] for k in self.outputs])

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Record length ``N * sample_time`` in s."""
        return self.n_samples * float(self.sample_time)

    @property
    def closed_loop(self) -> bool:
        """True if a controller ran the arm during the experiment."""
        return self.controller is not None

    def reference_samples(self) -> np.ndarray:
        """(phi_ref, beta_ref, dphi_ref, dbeta_ref) at each sample, shape (N, 4); rad, rad/s."""
        if self.reference is None:
            raise ParameterError(f"{self.source}: the experiment has no reference")
        if isinstance(self.reference, Maneuver):
            theta, dtheta, _ = self.reference(self.t - self.t[0])
            return np.hstack((theta, dtheta))
        return np.asarray(self.reference)

    def maneuver(self) -> Maneuver | None:
        """The reference as a :class:`~flexctl.Maneuver`, if it is one.

        A tabulated reference that rests at one pose, or steps once from one pose to another
        with zero rates (a set-point step, the usual identification run), becomes a step
        maneuver switching half a sample before the first sample at the new pose, so it is
        re-simulated exactly. Anything else gives ``None``.
        """
        ref = self.reference
        if ref is None or isinstance(ref, Maneuver):
            return ref
        r = np.asarray(ref)
        if np.any(r[:, 2:] != 0.0):
            return None
        jumps = np.flatnonzero(np.any(np.diff(r[:, :2], axis=0) != 0.0, axis=1))
        if jumps.size > 1:
            return None
        start, end = tuple(r[0, :2]), tuple(r[-1, :2])
        k = int(jumps[0]) + 1 if jumps.size else 1
        return Maneuver(start=start, end=end, duration=0.0, profile="step",
                        t_start=(k - 0.5) * float(self.sample_time))

    def with_outputs(self, outputs: Sequence[str]) -> Experiment:
        """The same experiment keeping only the measured signals ``outputs``."""
        missing = [o for o in outputs if o not in self.measurements]
        if missing:
            raise ParameterError(f"{self.source}: no measured column {', '.join(missing)}; it "
                                 f"has {', '.join(self.outputs)}")
        return dataclasses.replace(self, measurements={o: self.measurements[o] for o in outputs})

    def check_outputs(self, arm: FlexibleArm) -> None:
        """Raise :class:`ParameterError` naming the column if a signal is not in the catalogue."""
        valid = output_names(arm)
        for name in self.outputs:
            if name not in valid:
                raise ParameterError(f"{self.source}: column {name!r} is not an output of the "
                                     f"arm; valid names: {', '.join(valid)}")


# ----------------------------------------------------------------- parameters


def state_feedback_law(exp: Experiment, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray]:
    fb = exp.controller.state_feedback(arm)  # type: ignore[union-attr]
    if fb is None:
        kind = exp.controller.kind  # type: ignore[union-attr]
        raise ParameterError(
            f"{exp.source}: the linear re-simulation closes the loop of a static "
            f"state-feedback law (PD, LQR); {kind!r} has its own state (an observer, a "
            "delay). It is re-simulated on the nonlinear arm (model='nonlinear', running on "
            "the model's exact readings), which needs the reference as a Maneuver or a "
            "single set-point step; record one, or fit the plant's frequency response "
            "(inputs tau1, tau2)")
    return np.asarray(fb[0], dtype=float), np.asarray(fb[1], dtype=float)


def f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def dlsim(A, B, C, D, U, x0=None):
    """y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k] from x[0] = x0 (default 0);
    U (N, m) -> (N, p)."""
    N = U.shape[0]
    X = np.empty((N, A.shape[0]))
    BU = U @ B.T                       # the input's share of every step at once
    x = np.zeros(A.shape[0]) if x0 is None else np.array(x0, dtype=float)
    At = A.T
    for k in range(N):
        X[k] = x
        x = x @ At + BU[k]
    return X @ C.T + U @ D.T


def closed_loop_matrix(arm: FlexibleArm, experiment: Experiment) -> np.ndarray:
    """State matrix of the sampled loop of the linearised arm at the experiment's pose.

    ``x[k+1] = A x[k]`` with the experiment's controller (sampled at the data rate; a
    continuous law is closed first and then sampled), shape (n_x, n_x).
    """
    if not experiment.closed_loop:
        raise ParameterError(f"{experiment.source}: an open-loop experiment has no loop")
    sys = linearize(arm, *experiment.pose, outputs=("phi",))
    A, B = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    K, _ = state_feedback_law(experiment, arm)
    ts = float(experiment.sample_time)
    if experiment.controller.sample_time is None:  # type: ignore[union-attr]
        return zoh(A - B @ K, B, ts)[0]
    Ad, Bd = zoh(A, B, ts)
    return Ad - Bd @ K
