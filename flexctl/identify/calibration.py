r"""Calibrate the arm model to measured data: an :class:`Experiment` record and :func:`calibrate`.

Lab data is usually recorded in closed loop: a digital PD holds or moves the arm while the
torques it applied and the encoders are logged. Replaying such torques open loop on a model
drifts through the rigid modes (two integrators per joint, driven by the small errors of any
wrong parameter), so the fit here re-simulates the experiment the way it was run:

* **closed loop** (``experiment.controller`` given): the recorded reference drives the loop of
  the linearised plant at the experiment's pose closed by the same controller law
  (``tau = F r - K x``, sampled with a zero-order hold like the real one, or continuous). The
  model predicts the measured outputs *and* the torques; both enter the residual. This is an
  output-error model that is well posed whatever the rigid modes do, because the loop holds
  them.
* **open loop** (no controller): the recorded torques drive the linearised plant (zero-order
  hold). Use it for short records that leave the arm near rest. From a start far from the
  arm (the hub inertia off by a factor three, say) a time-domain fit of an open-loop chirp can
  stop in a wrong minimum where the oscillations line up a period late; the report then shows
  large residuals and correlated, unidentifiable estimates. Start such a fit from the modes of
  :func:`flexctl.measured_modes`, or record in closed loop.

A **measured frequency response** (:class:`~flexctl.identify.frf.FrequencyExperiment`, from a
swept sine or :func:`flexctl.identify.identification.frequency_experiment`) is compared with the
linearisation's response at its pose by the logarithm of their ratio (log-magnitude and
phase, :func:`flexctl.identify.frf.frf_residual`); its channels are plant responses (torque
inputs) or, under a recorded controller, the loop's. It mixes freely with time series.

With ``model="nonlinear"`` (the default ``"auto"`` takes it whenever it applies) a closed-loop
experiment whose reference is a :class:`~flexctl.Maneuver` or a tabulated set-point step is
re-simulated on the nonlinear arm by :func:`flexctl.simulate` (the compiled path, for every
law it runs: PD, LQR, LQG, delayed laws). A law with its own state (an LQG's observer) is
re-simulated reading the model's outputs exactly: the sensor noise it fed back on the arm is
not predicted and stays in the residual (unbiased for a noise independent of the reference,
but the standard errors are then optimistic). The linear model closes the loop of static
state feedback (PD, LQR) only. The nonlinear re-simulation is exact for moves of any size; the
linear model is biased by a few percent already for 0.1 rad steps, since the modes change
with the joint-2 angle.

The fit is :func:`scipy.optimize.least_squares` (trust-region reflective, bounded) on the
logarithms of the chosen parameters. Each channel of each experiment is scaled first by the
spread of its measurement, then, in a second pass from the first solution, by its own
residual (an estimate of its noise level). The covariance of the estimate is taken from the
Jacobian at the solution with each channel weighted by its residual variance:

.. math:: \operatorname{cov}(\log p) \approx (J_w^T J_w)^{+}, \qquad
          J_w = \operatorname{diag}(1/\sigma_c)\, J,

which assumes white residuals (quantisation and model error make the standard errors somewhat
optimistic). A channel's weight is never above its data's noise (below), so a channel fitted
below what its record resolves claims no precision it does not have.

Parameters with no effect on the data, or pairs whose estimates are correlated beyond
:data:`CORRELATION_LIMIT` with either standard error above :data:`SEPARATION_LIMIT`, are
reported as not (separately) identifiable.

Every fit is then checked against the data's own noise (:mod:`flexctl.identify.fit_check`):
it passes when every time-series channel's RMS residual is at most :data:`NOISE_FACTOR` (10)
times the noise its data allow (a stated ``noise``, else the larger of the quantisation step
over sqrt(12) and the white noise estimated from the record). A fit that does not is a failed
fit: ``success`` is False, the report says why and what to try next, and no standard error or
identifiability is claimed for it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..design.sensors import Sensors
from ..errors import DesignError, ParameterError, SimulationError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize, output_function
from ..model.parameters import ArmParameters, check_positive
from ..sim.controllers import Controller
from ..sim.fast import supports
from .experiment import (
    REFERENCE_COLUMNS,
    Experiment,
    closed_loop_matrix,
    dlsim,
    f64,
    state_feedback_law,
    zoh,
)
from .fit_check import NOISE_FACTOR, FitCheck, check_fit, check_noise
from .frf import FrequencyExperiment, frf_residual, model_frequency_response

__all__ = [
    "Experiment",
    "FittedParameter",
    "CalibrationResult",
    "calibrate",
    "fit_names",
    "predict",
    "closed_loop_matrix",
    "CORRELATION_LIMIT",
    "REFERENCE_COLUMNS",
    "NOISE_FACTOR",
]

#: |correlation| above which two estimates are reported as not separately identifiable.
CORRELATION_LIMIT = 0.98
#: Relative standard error (of the log-parameter) above which a parameter is not identifiable.
UNCERTAINTY_LIMIT = 0.5
#: Relative standard error below which two correlated estimates still count as separated.
SEPARATION_LIMIT = 0.01
#: Start of a fitted field that is 0 in the start parameters (the fit works on logarithms).
ZERO_START = {"structural_damping": 1e-6, "joint_damping": 1e-6, "payload_mass": 1e-6,
              "joint2_mass": 1e-6, "joint1_mass": 1e-6}
#: Fields that damp or resist motion without moving the natural frequencies (left out of a
#: modal start).
_NO_FREQUENCY = ("structural_damping", "joint_damping", "coulomb_friction", "friction_velocity")
#: Fields that cannot be fitted (integers).
_FIELDS = tuple(f.name for f in dataclasses.fields(ArmParameters))
# the mesh, and the model's switches (bool, str): not numbers a fit can move
_NOT_FITTABLE = ("n_elements",) + tuple(
    name for name in _FIELDS if isinstance(getattr(ArmParameters(), name), (bool, str)))


@dataclass(frozen=True)
class _Param:
    name: str           # "hub_inertia", "flexural_rigidity" (both links), "flexural_rigidity[2]"
    field: str
    index: int | None   # None: scalar field, or both entries of a pair by one factor
    start: Any          # start value of the field (float or pair), zeros replaced


def fit_names() -> tuple[str, ...]:
    """Every name :func:`calibrate` accepts in ``fit``.

    A pair field (``flexural_rigidity``) scales both links by one factor; ``field[1]`` or
    ``field[2]`` fits one link (or joint) alone.
    """
    out = []
    for name in _FIELDS:
        if name in _NOT_FITTABLE:
            continue
        out.append(name)
        if isinstance(getattr(ArmParameters(), name), tuple):
            out += [f"{name}[1]", f"{name}[2]"]
    return tuple(out)


def _parse_fit(params: ArmParameters, fit: Sequence[str] | str) -> list[_Param]:
    if isinstance(fit, str):
        fit = [f.strip() for f in fit.split(",") if f.strip()]
    fit = list(fit)
    if not fit:
        raise ParameterError("fit must name at least one parameter")
    valid = fit_names()
    out, fields_seen = [], {}
    for name in fit:
        if name not in valid:
            raise ParameterError(f"cannot fit {name!r}; choose from {', '.join(valid)}")
        base, index = name, None
        if name.endswith("]"):
            base, index = name[:-3], int(name[-2]) - 1
        prev = fields_seen.get(base)
        if prev is not None and (prev is None or index is None or prev == index
                                 or prev == "all"):
            raise ParameterError(f"fit names {base} twice (as {name!r})")
        fields_seen[base] = "all" if index is None else index
        value = getattr(params, base)
        floor = ZERO_START.get(base, 0.0)
        if isinstance(value, tuple):
            value = tuple(v if v > 0 else floor for v in value)
            if min(value if index is None else (value[index],)) <= 0:
                raise ParameterError(f"{name} is 0 and has no start value; give start=")
        else:
            value = value if value > 0 else floor
            if value <= 0:
                raise ParameterError(f"{name} is 0 and has no start value; give start=")
        out.append(_Param(name, base, index, value))
    return out


def _apply(params: ArmParameters, spec: list[_Param], z: np.ndarray) -> ArmParameters:
    """Parameters with each fitted field at ``start * exp(z)``."""
    changes: dict[str, Any] = {}
    for p, zk in zip(spec, z):
        f = math.exp(float(zk))
        if isinstance(p.start, tuple):
            cur = list(changes.get(p.field, getattr(params, p.field)))
            if p.index is None:
                cur = [s * f for s in p.start]
            else:
                cur[p.index] = p.start[p.index] * f
            changes[p.field] = tuple(cur)
        else:
            changes[p.field] = p.start * f
    return params.replace(**changes)


def _value(p: _Param, params: ArmParameters) -> float:
    v = getattr(params, p.field)
    return float(v[0 if p.index is None else p.index]) if isinstance(v, tuple) else float(v)


# ---------------------------------------------------------------- prediction
def _channels(exp: Experiment | FrequencyExperiment) -> tuple[str, ...]:
    if isinstance(exp, FrequencyExperiment):
        return exp.labels
    return exp.outputs + (("tau1", "tau2") if exp.closed_loop else ())


def _data(exp: Experiment | FrequencyExperiment) -> np.ndarray:
    if isinstance(exp, FrequencyExperiment):
        return exp.G
    return np.hstack((exp.y, exp.tau)) if exp.closed_loop else exp.y


def _rows(exp: Experiment | FrequencyExperiment) -> int:
    """Residual rows per channel: samples, or log-magnitude and phase per frequency."""
    return 2 * exp.n_frequencies if isinstance(exp, FrequencyExperiment) else exp.n_samples


def predict(params: ArmParameters, experiment: Experiment | FrequencyExperiment, *,
            model: str = "linear") -> np.ndarray:
    """What the model predicts for each channel of ``experiment``.

    Parameters
    ----------
    params : ArmParameters
        The arm to simulate.
    experiment : Experiment or FrequencyExperiment
        A frequency response is predicted by the linearisation at its pose
        (:func:`flexctl.identify.frf.model_frequency_response`; ``model`` is ignored).
    model : {"auto", "linear", "nonlinear"}
        ``"linear"``: the linearised plant at the experiment's pose (see the module
        docstring). ``"nonlinear"``: :func:`flexctl.simulate` of the nonlinear arm in closed
        loop (needs a controller and a :class:`~flexctl.Maneuver` reference). ``"auto"``:
        nonlinear when the experiment allows it, else linear.

    Returns
    -------
    ndarray, shape (N, p) or (N, p + 2)
        The measured outputs (absolute, SI units), then for a closed-loop experiment the
        torques (tau1, tau2) in N m. For a frequency response: shape (k, channels), complex.
    """
    if isinstance(experiment, FrequencyExperiment):
        return model_frequency_response(params, experiment)
    arm = FlexibleArm(params)
    experiment.check_outputs(arm)
    if model == "auto":
        model = _auto_model(experiment, arm)
    if model == "nonlinear":
        return _predict_nonlinear(arm, experiment)
    if model != "linear":
        raise ParameterError(f"model must be 'auto', 'linear' or 'nonlinear'; got {model!r}")
    exp, ts = experiment, float(experiment.sample_time)
    dx0 = exp.start_state(arm) - arm.pose_state(*exp.pose)
    sys = linearize(arm, *exp.pose, outputs=exp.outputs)
    y0 = sys.operating_point.y0
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if not exp.closed_loop:
        (Ad, Bd), Cd, Dd = zoh(A, B, ts), C, D
        u = exp.tau
    else:
        K, F = state_feedback_law(exp, arm)
        r0 = np.r_[exp.pose, 0.0, 0.0]
        x0 = arm.pose_state(*exp.pose)
        # the law acts on absolute states: tau = F r - K x = F dr - K dx + (F r0 - K x0); the
        # constant (zero for a PD at rest on its reference) enters as a fifth input of ones
        Fb = np.hstack((F, (F @ r0 - K @ x0)[:, None]))
        u = np.hstack((exp.reference_samples() - r0, np.ones((exp.n_samples, 1))))
        ctrl_ts = exp.controller.sample_time  # type: ignore[union-attr]
        Cd = np.vstack((C - D @ K, -K))         # outputs, then the torques
        Dd = np.vstack((D @ Fb, Fb))
        if ctrl_ts is None:  # continuous law: close the loop, hold the reference per sample
            Ad, Bd = zoh(A - B @ K, B @ Fb, ts)
        else:
            if abs(ctrl_ts - ts) > 1e-9 * ts:
                raise ParameterError(f"{exp.source}: the controller samples every {ctrl_ts:g} s "
                                     f"but the data every {ts:g} s; record at the "
                                     "controller's rate")
            Ad0, Bd0 = zoh(A, B, ts)
            Ad, Bd = Ad0 - Bd0 @ K, Bd0 @ Fb    # x+ = Ad0 x + Bd0 (F r - K x)
        y0 = np.r_[y0, 0.0, 0.0]
    return dlsim(f64(Ad), f64(Bd), f64(Cd), f64(Dd), f64(u), dx0) + y0


def _auto_model(exp: Experiment | FrequencyExperiment, arm: FlexibleArm) -> str:
    """``"nonlinear"`` for a closed-loop record the compiled path re-simulates (any law it
    runs on this arm's mesh, whose reference is a maneuver or a set-point step)."""
    if isinstance(exp, FrequencyExperiment):
        return "frequency"
    compiled = exp.closed_loop and supports(exp.controller, arm)  # type: ignore[arg-type]
    return "nonlinear" if compiled and exp.maneuver() is not None else "linear"


def _model_controller(controller: Controller) -> Controller:
    """The recorded controller reading the model's outputs exactly: an estimator's sensor
    noise and quantisation are dropped (the record's noise is what the residual measures;
    a seeded noise of the re-simulation would be another realisation of it)."""
    sensors = getattr(controller, "sensors", None)
    if isinstance(sensors, Sensors) and (sensors.noise_std or sensors.rate_noise_std
                                         or sensors.quantization):
        exact = dataclasses.replace(sensors, noise_std=0.0, rate_noise_std=0.0,
                                    quantization=0.0)
        return dataclasses.replace(controller, sensors=exact)  # type: ignore[type-var]
    return controller


def _predict_nonlinear(arm: FlexibleArm, exp: Experiment) -> np.ndarray:
    from ..sim.simulation import simulate

    man = exp.maneuver() if exp.closed_loop else None
    if man is None:
        raise ParameterError(f"{exp.source}: model='nonlinear' re-simulates a closed-loop "
                             "experiment whose reference is a Maneuver or a set-point step")
    res = simulate(arm, _model_controller(exp.controller), man,  # type: ignore[arg-type]
                   exp.t[-1] - exp.t[0],
                   float(exp.sample_time), x0=exp.start_state(arm), rtol=1e-8, atol=1e-12)
    n = exp.n_samples
    x, tau = res.x[:n], res.tau[:n]
    return np.hstack((output_function(arm, exp.outputs)(x, tau), tau))


# ------------------------------------------------------------------ result
@dataclass(frozen=True)
class FittedParameter:
    """One fitted parameter.

    Attributes
    ----------
    name : str
        As given in ``fit`` (``hub_inertia``, ``flexural_rigidity``, ``flexural_rigidity[2]``).
    start, value : float
        Start and fitted value in SI units (link 1's entry for a pair fitted as one).
    std_error : float
        First-order standard error in the same units (``inf`` if not identifiable).
    ci95 : (float, float)
        95 % confidence interval, from the log-parameter's standard error.
    identifiable : bool
        False if the data do not fix it (no effect, too uncertain, or correlated with another).
    """

    name: str
    start: float
    value: float
    std_error: float
    ci95: tuple[float, float]
    identifiable: bool

    @property
    def relative_error(self) -> float:
        """Standard error over value (dimensionless)."""
        return self.std_error / abs(self.value) if self.value else math.inf


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """What :func:`calibrate` found; :func:`flexctl.plots.plot_calibration` draws it.

    Attributes
    ----------
    params, start : ArmParameters
        Fitted and start parameters (every field; only the fitted ones differ).
    parameters : tuple of FittedParameter
        One per fitted name, in the order of ``fit``.
    correlation : ndarray, shape (k, k)
        Correlations of the log-parameter estimates (NaN where not identifiable).
    statements : tuple of str
        Plain sentences on what the data do not determine; empty if everything is identified.
    experiments : tuple of Experiment
    channels : tuple of tuple of str
        Channels fitted per experiment (measured outputs, then tau1, tau2 in closed loop;
        ``output/input`` for a frequency response).
    before, after : tuple of ndarray
        Model predictions per experiment with the start and the fitted parameters, each
        shape (N, len(channels)) (complex, (k, len(channels)) for a frequency response).
    rms_before, rms_after : tuple of ndarray
        RMS residual per channel per experiment, in the channel's units (for a frequency
        response: of the weighted log-ratio, magnitude in nepers and phase in rad).
    cost : float
        Final least-squares cost (half the sum of scaled squared residuals).
    nfev : int
    message : str
        The optimiser's report.
    models : tuple of str
        How each experiment was re-simulated: ``"linear"``, ``"nonlinear"``, or
        ``"frequency"`` (the linearisation's frequency response).
    success : bool
        The fit explains its data: :attr:`check` passed (whether the optimiser met its
        tolerances is in ``message`` and ``info["optimizer_success"]``). A failed fit's
        parameters carry no standard error (nan) and are not identified.
    check : FitCheck or None
        Each time-series channel's residual against its noise
        (:func:`flexctl.identify.fit_check.check_fit`).
    failure : str
        Why the fit failed and what to try next ("" for a fit that passed).
    warnings : tuple of str
        What the fit went on despite (a start whose linear loop is not stable but whose
        re-simulation of the record stays finite).
    """

    params: ArmParameters
    start: ArmParameters
    parameters: tuple[FittedParameter, ...]
    correlation: np.ndarray
    statements: tuple[str, ...]
    experiments: tuple[Experiment, ...]
    channels: tuple[tuple[str, ...], ...]
    before: tuple[np.ndarray, ...]
    after: tuple[np.ndarray, ...]
    rms_before: tuple[np.ndarray, ...]
    rms_after: tuple[np.ndarray, ...]
    cost: float
    nfev: int
    success: bool
    message: str
    models: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)
    check: FitCheck | None = None
    failure: str = ""
    warnings: tuple[str, ...] = ()

    def __getitem__(self, name: str) -> FittedParameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def __repr__(self) -> str:
        """One line: the fitted values with their relative standard errors (``report()``
        has the rest; the dataclass default printed every prediction array)."""
        if not self.success:  # no error is claimed for a fit that does not explain its data
            fits = ", ".join(f"{p.name}={p.value:.4g}" for p in self.parameters)
            return (f"CalibrationResult(FAILED FIT: {fits}; {len(self.experiments)} "
                    f"experiment(s), {self.nfev} evaluations, success=False)")
        fits = ", ".join(f"{p.name}={p.value:.4g} (+-{100 * p.relative_error:.2g} %)"
                         if math.isfinite(p.std_error) else f"{p.name}={p.value:.4g} (+-inf)"
                         for p in self.parameters)
        return (f"CalibrationResult({fits}; {len(self.experiments)} experiment(s), "
                f"{self.nfev} evaluations, success={self.success})")

    @property
    def identifiable(self) -> dict[str, bool]:
        """Whether each fitted parameter is determined by the data."""
        return {p.name: p.identifiable for p in self.parameters}

    def report(self) -> str:
        """The fit report as plain text: values, errors, residuals and identifiability.

        A failed fit (``success`` False) starts with ``FAILED FIT``, the reason and the next
        step, and lists its values without standard errors or identifiability.
        """
        kinds = ", ".join(sorted(set(self.models)))
        lines = [f"calibration on {len(self.experiments)} experiment(s) ({kinds} model), "
                 f"{self.nfev} evaluations: {self.message}"]
        lines += [f"warning: {w}" for w in self.warnings]
        if not self.success:
            lines.append(f"FAILED FIT: {self.failure}")
            lines.append(f"{'parameter':<24}{'start':>12}{'last value':>12}  (no standard "
                         "error: the fit does not explain its data)")
            lines += [f"{p.name:<24}{p.start:>12.4g}{p.value:>12.4g}" for p in self.parameters]
            lines += self._residual_lines()
            return "\n".join(lines)
        lines.append(f"{'parameter':<24}{'start':>12}{'fitted':>12}{'std err':>10}"
                     f"{'95 % interval':>26}  identifiable")
        for p in self.parameters:
            err = f"{100 * p.relative_error:.2g} %" if math.isfinite(p.std_error) else "inf"
            ci = f"{p.ci95[0]:.4g} .. {p.ci95[1]:.4g}" if math.isfinite(p.ci95[1]) else "-"
            lines.append(f"{p.name:<24}{p.start:>12.4g}{p.value:>12.4g}{err:>10}{ci:>26}  "
                         f"{'yes' if p.identifiable else 'NO'}")
        names = [p.name for p in self.parameters]
        pairs = [(names[i], names[j], self.correlation[i, j]) for i in range(len(names))
                 for j in range(i + 1, len(names))
                 if np.isfinite(self.correlation[i, j]) and abs(self.correlation[i, j]) > 0.5]
        if pairs:
            lines.append("correlations above 0.5: " + ", ".join(
                f"{a} / {b} {c:+.3f}" for a, b, c in pairs))
        lines += self._residual_lines()
        lines += list(self.statements) or ["every fitted parameter is identified by the data"]
        return "\n".join(lines)

    def _residual_lines(self) -> list[str]:
        lines = []
        for exp, ch, rb, ra in zip(self.experiments, self.channels, self.rms_before,
                                   self.rms_after):
            kind = ("RMS log-ratio residual (nepers and rad)"
                    if isinstance(exp, FrequencyExperiment) else "RMS residual")
            lines.append(f"{exp.source}: {kind} " + ", ".join(
                f"{c} {b:.3g} -> {a:.3g}" for c, b, a in zip(ch, rb, ra)))
        if self.check is not None and self.check.channels:
            lines.append("against the data's noise (pass: every channel at most "
                         f"{NOISE_FACTOR:g} times its noise): " + ", ".join(
                             f"{c.channel} {c.ratio:.3g} x {c.noise:.3g} ({c.basis})"
                             for c in self.check.channels))
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: fitted values, errors, correlations and statements."""
        return {
            "models": list(self.models), "nfev": self.nfev, "success": self.success,
            "message": self.message, "cost": self.cost, "failure": self.failure,
            "warnings": list(self.warnings),
            "check": None if self.check is None else self.check.to_dict(),
            "parameters": [dataclasses.asdict(p) for p in self.parameters],
            "correlation": np.where(np.isfinite(self.correlation), self.correlation,
                                    None).tolist(),
            "statements": list(self.statements),
            "rms_before": {e.source: dict(zip(c, map(float, r))) for e, c, r in
                           zip(self.experiments, self.channels, self.rms_before)},
            "rms_after": {e.source: dict(zip(c, map(float, r))) for e, c, r in
                          zip(self.experiments, self.channels, self.rms_after)},
            "params": self.params.to_dict(),
            "modal_start": None if not self.info.get("modes") else {
                key: [np.asarray(v, dtype=float).tolist() for v in values]
                for key, values in self.info["modes"].items()},
        }


# --------------------------------------------------------------------- fit
def _bounds(spec: list[_Param], params: ArmParameters, bounds: Mapping[str, tuple] | None,
            span: float) -> tuple[np.ndarray, np.ndarray]:
    bounds = dict(bounds or {})
    unknown = set(bounds) - {p.name for p in spec}
    if unknown:
        raise ParameterError(f"bounds name parameters that are not fitted: "
                             f"{', '.join(sorted(unknown))}")
    lo, hi = np.empty(len(spec)), np.empty(len(spec))
    for k, p in enumerate(spec):
        s = p.start[0 if p.index is None else p.index] if isinstance(p.start, tuple) else p.start
        if p.name in bounds:
            b = bounds[p.name]
            try:
                a, c = (float(v) for v in b)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"bounds[{p.name!r}] must be (low, high); got {b!r}") from exc
            if not (0 < a < c) or not math.isfinite(c):
                raise ParameterError(f"bounds[{p.name!r}] must satisfy 0 < low < high; got {b!r}")
            if not a <= s <= c:
                raise ParameterError(f"the start of {p.name} ({s:g}) is outside its bounds "
                                     f"{a:g} .. {c:g}")
            lo[k], hi[k] = math.log(a / s), math.log(c / s)
        else:
            lo[k], hi[k] = -math.log(span), math.log(span)
            if p.field in ZERO_START and _value(p, params) == 0.0:
                lo[k], hi[k] = -math.log(1e3), math.log(1e6)  # from the floor up to 1e6 x
    return lo, hi


def _raw_residual(y: np.ndarray, exp, d: np.ndarray) -> np.ndarray:
    """Model minus data per channel: (N, c) in the channel's units for a time record, (2 k, c)
    weighted log-ratio (log-magnitude, then phase) for a frequency response."""
    if isinstance(exp, FrequencyExperiment):
        return frf_residual(y, exp)
    return y - d


def _rms(y: np.ndarray, exp, d: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(_raw_residual(y, exp, d) ** 2, axis=0))


def _residuals(exps, channels_scale, data, models, params, spec):
    def fun(z):
        try:
            cand = _apply(params, spec, z)
        except ParameterError:
            return None
        out = []
        for exp, scale, d, model in zip(exps, channels_scale, data, models):
            try:
                with np.errstate(all="ignore"):
                    y = predict(cand, exp, model=model)
                    r = _raw_residual(y, exp, d) / scale
            except SimulationError:
                return None
            if not np.all(np.isfinite(r)) or np.max(np.abs(r)) > 1e6:
                return None  # an unstable or diverging candidate loop
            out.append(r.ravel())
        return np.concatenate(out)
    return fun


def calibrate(
    params: ArmParameters,
    experiments: Experiment | Sequence[Experiment],
    fit: Sequence[str] | str = ("hub_inertia", "flexural_rigidity"),
    *,
    model: str = "auto",
    bounds: Mapping[str, tuple[float, float]] | None = None,
    span: float = 100.0,
    max_nfev: int = 50,
    reweight: bool = True,
    init: str = "auto",
    noise: Mapping[str, float] | None = None,
) -> CalibrationResult:
    """Fit arm parameters to measured experiments by least squares on log-parameters.

    Parameters
    ----------
    params : ArmParameters
        Start parameters (e.g. the paper's defaults); every field not fitted stays as it is,
        and the mesh (``n_elements``) is the model's.
    experiments : Experiment, FrequencyExperiment, or a sequence of them
        One or several experiments, at the same or different poses: time series and
        measured frequency responses (:class:`~flexctl.identify.frf.FrequencyExperiment`,
        compared by log-magnitude and phase with the linearisation at its pose) mixed freely.
    fit : sequence of str or comma-separated str
        Parameters to fit, from :func:`fit_names`: any float field of
        :class:`~flexctl.ArmParameters`; a pair field fits both links by one factor,
        ``field[1]`` / ``field[2]`` one link alone. A field that is 0 starts from
        :data:`ZERO_START`.
    model : {"auto", "linear", "nonlinear"}
        How each experiment is re-simulated (see the module docstring): ``"auto"`` takes the
        nonlinear closed loop for an experiment whose reference is a
        :class:`~flexctl.Maneuver` and the linearised plant otherwise.
    bounds : mapping of str to (float, float), optional
        Bounds in SI units per fitted name; by default ``start / span .. start * span``
        (from a zero start: ``ZERO_START / 1e3 .. ZERO_START * 1e6``).
    span : float
        Default bound factor (> 1).
    max_nfev : int
        Most residual evaluations of the optimiser (per pass).
    reweight : bool
        Refit once with each channel weighted by its residual from the first fit (an estimate
        of its noise), so a noisy sensor does not outweigh a precise one.
    init : {"auto", "start", "modes"}
        Where the fit starts. ``"start"``: at ``params``. ``"modes"``: first match the
        model's natural frequencies to the resonance peaks of the frequency responses and
        open-loop records (:func:`flexctl.identify.identification.modal_start`; damping and
        friction stay at their start; a structural damping fitted from zero starts at 1 %
        damping of the lowest measured mode), then fit everything from there. Far from the arm a
        response fit can stop in a wrong minimum (a model resonance locked onto the wrong
        measured one); the frequencies alone have a wide basin. ``result.info["modes"]`` holds
        the peaks matched. ``"auto"``: ``"modes"`` if a frequency response or an open-loop
        record shows resonance peaks, else ``"start"`` (closed-loop time records hold the
        rigid modes and are fitted well from far away).
    noise : mapping of str to float, optional
        Noise standard deviation per channel name (``phi``, ``tau1``, ...; SI units) that
        replaces the one estimated from the records in the check of the fit (see the module
        docstring and :mod:`flexctl.identify.fit_check`).

    Returns
    -------
    CalibrationResult
        ``success`` is False for a fit whose residual is far above its data's noise, with
        the reason and the next step in ``failure``.

    Raises
    ------
    ParameterError
        For an unknown parameter name, a column not in the output catalogue, bad bounds.
    DesignError
        If the start model's re-simulation of a closed-loop record diverges (the output
        error needs a start whose re-simulated loop stays finite over the record; a linear
        loop that is not stable while the re-simulation stays finite is only warned of), or
        the optimiser fails.

    Examples
    --------
    Recover the hub inertia (2e-4 kg m^2, twice the default) from a simulated closed-loop
    record of the hub and motor encoders:

    >>> true = flexctl.ArmParameters(n_elements=(2, 2), hub_inertia=2e-4)
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> res = flexctl.simulate(flexctl.FlexibleArm(true), flexctl.PD(), ref, t_final=1.0,
    ...                        dt_out=1e-2)
    >>> exp = flexctl.Experiment(res.t, res.tau, {"phi": res.phi, "gamma": res.gamma},
    ...                          controller=flexctl.PD(), reference=ref)
    >>> cal = flexctl.calibrate(flexctl.ArmParameters(n_elements=(2, 2)), exp, fit="hub_inertia")
    >>> cal.success, f"{cal.params.hub_inertia:.3e} kg m^2"
    (True, '2.000e-04 kg m^2')
    """
    if not isinstance(params, ArmParameters):
        raise ParameterError(f"params must be ArmParameters; got {type(params).__name__}")
    kinds = (Experiment, FrequencyExperiment)
    exps = (experiments,) if isinstance(experiments, kinds) else tuple(experiments)
    if not exps or not all(isinstance(e, kinds) for e in exps):
        raise ParameterError("experiments must be one or more Experiment or "
                             "FrequencyExperiment records")
    if model not in ("auto", "linear", "nonlinear"):
        raise ParameterError(f"model must be 'auto', 'linear' or 'nonlinear'; got {model!r}")
    start_arm = FlexibleArm(params)
    models = tuple(_auto_model(e, start_arm) if model == "auto"
                   or isinstance(e, FrequencyExperiment) else model for e in exps)
    for e in exps:
        if isinstance(e, Experiment) and e.reference is not None and e.controller is None:
            raise ParameterError(f"{e.source}: the record has a reference (phi_ref, beta_ref) "
                                 "but no controller; a closed-loop record is fitted with the "
                                 "controller that ran it")
    span = check_positive("span", span)
    if span <= 1.0:
        raise ParameterError(f"span must be > 1; got {span!r}")
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, int) or max_nfev < 1:
        raise ParameterError(f"max_nfev must be an integer >= 1; got {max_nfev!r}")
    stated_noise = check_noise(noise)
    spec = _parse_fit(params, fit)
    start_params = _apply(params, spec, np.zeros(len(spec)))
    data = [_data(e) for e in exps]
    channels = tuple(_channels(e) for e in exps)
    # scale each channel by the spread of its measurement (a flat channel by its level or 1);
    # a frequency response's log-ratio residual is dimensionless already
    scales = []
    for e, d in zip(exps, data):
        if isinstance(e, FrequencyExperiment):
            scales.append(np.ones(d.shape[1]))
            continue
        s = d.std(axis=0)
        scales.append(np.where(s > 0, s, np.maximum(np.abs(d).max(axis=0), 1.0)))
    before, warned = _replay_start(exps, models, data, start_params)
    rows = [_rows(e) for e in exps]
    n_res = sum(r * d.shape[1] for r, d in zip(rows, data))
    penalty = np.full(n_res, 1e3)
    lo, hi = _bounds(spec, params, bounds, span)
    if init not in ("auto", "start", "modes"):
        raise ParameterError(f"init must be 'auto', 'start' or 'modes'; got {init!r}")
    nfev = 0
    z, modes_info = _initial_guess(init, exps, params, spec, lo, hi)
    # Pass 1 weighs each channel by its signal's spread; pass 2 by its residual (its noise,
    # estimated), so a noisy sensor cannot outweigh a clean one: maximum likelihood for white
    # noise of unknown level per channel.
    for k in range(2 if reweight else 1):
        fun = _residuals(exps, scales, data, models, params, spec)

        def safe(zz, fun=fun):
            r = fun(zz)
            return penalty if r is None else r

        try:
            sol = least_squares(safe, z, bounds=(lo, hi), method="trf", x_scale=1.0,
                                diff_step=1e-3, max_nfev=max_nfev)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise DesignError(f"calibration failed: {exc}") from exc
        z, nfev = sol.x, nfev + int(sol.nfev)
        fitted = _apply(params, spec, z)
        after = [predict(fitted, e, model=m) for e, m in zip(exps, models)]
        rms_a = tuple(_rms(a, e, d) for a, e, d in zip(after, exps, data))
        if k == 0 and reweight:
            scales = [np.maximum(ra, 1e-9 * s) for ra, s in zip(rms_a, scales)]
    rms_b = tuple(_rms(b, e, d) for b, e, d in zip(before, exps, data))

    check = check_fit([(e.source, c, d, ra) for e, c, d, ra in
                       zip(exps, channels, data, rms_a) if isinstance(e, Experiment)],
                      stated_noise)
    # covariance with each channel weighted by its residual variance (scaled units), but never
    # by less than its data's noise: a residual below what the data resolve (a noiseless
    # channel fitted to round-off) would claim a precision the record does not hold
    floors = iter(c.noise for c in check.channels)
    sigma = [ra if isinstance(e, FrequencyExperiment) else
             np.maximum(ra, [next(floors) for _ in ra]) for e, ra in zip(exps, rms_a)]
    J = np.asarray(sol.jac, dtype=float)
    w = np.concatenate([np.tile(1.0 / np.maximum(sg / s, 1e-300), r)
                        for sg, s, r in zip(sigma, scales, rows)])
    Jw = J * w[:, None]
    parameters, corr, statements = _uncertainty(spec, params, fitted, Jw, sol.x, lo, hi)
    # success is whether the fit explains its data, not whether the optimiser met its
    # tolerances: one stopped by max_nfev at the noise floor is a usable fit (its message says
    # so), one converged far above it is not
    failure = "" if check.passed else f"{check.sentence()}. {_next_step(exps, models)}"
    if failure:  # no standard error or identifiability is claimed for a failed fit
        parameters = tuple(dataclasses.replace(p, std_error=math.nan, ci95=(math.nan, math.nan),
                                               identifiable=False) for p in parameters)
        corr = np.full_like(corr, np.nan)
        statements = (f"the fit failed: {failure}",)
    return CalibrationResult(
        params=fitted, start=start_params, parameters=parameters, correlation=corr,
        statements=statements, experiments=exps, channels=channels, before=tuple(before),
        after=tuple(after), rms_before=rms_b, rms_after=rms_a, cost=float(sol.cost),
        nfev=nfev, success=not failure, message=str(sol.message),
        models=models, info={"scales": tuple(scales), "x": sol.x.copy(), "bounds": (lo, hi),
                             "modes": modes_info, "optimizer_success": bool(sol.success)},
        check=check, failure=failure, warnings=tuple(warned),
    )


def _replay_start(exps, models, data, start_params):
    """Each record re-simulated on the start model: the predictions before the fit and the
    warnings of a start whose linear loop is unstable; a start whose replay diverges is
    refused (:class:`DesignError`, saying what to change)."""
    before, warned = [], []
    start_arm = FlexibleArm(start_params)
    for e, m, d in zip(exps, models, data):
        radius = None
        if isinstance(e, Experiment) and e.closed_loop and \
                e.controller.state_feedback(start_arm) is not None:  # type: ignore[union-attr]
            radius = float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(start_arm, e)))))
        try:
            with np.errstate(all="ignore"):
                y = predict(start_params, e, model=m)
        except SimulationError:
            y = None  # the start's re-simulation diverged: refused below
        if isinstance(e, FrequencyExperiment):
            before.append(y)
            continue
        # the output-error fit needs a start whose re-simulation of the record stays finite
        # (a diverging one has no useful gradient); that is decided on the re-simulation the
        # fit runs, not on the linear loop's poles: a mode the linear loop leaves marginally
        # unstable (an undamped arm's highest, aliased) may grow by a few times over the record
        # and stay far below the data
        # an open-loop replay drifts by design: only a non-finite one is refused here, the rest
        # is the noise check's (which says why)
        runaway = _runaway(y, d, _channels(e), loose=not e.closed_loop)
        pole = "" if radius is None else (f" (largest sampled loop pole of the linear model "
                                          f"|z| = {radius:.4f})")
        if runaway and not e.closed_loop:
            raise DesignError(
                f"{e.source}: the open-loop replay of the record's torques on the start model "
                f"diverges: {runaway}; give the reference (phi_ref, beta_ref) and the "
                "controller that ran it, or fit a frequency response")
        if runaway:
            raise DesignError(
                f"{e.source}: the re-simulation of the record with the start model diverges"
                f"{pole}: {runaway}; the experiment's controller does not stabilise the start "
                f"model at the pose ({e.pose[0]:.3g}, {e.pose[1]:.3g}); start closer to the "
                "arm (e.g. a larger hub_inertia, or some structural_damping), or fit a "
                "frequency response or another experiment first")
        if radius is not None and radius > 1.0 + 1e-9:
            growth = radius ** e.n_samples
            warned.append(
                f"{e.source}: the linear loop of the start model at the pose ({e.pose[0]:.3g}, "
                f"{e.pose[1]:.3g}) is not stable (largest sampled loop pole |z| = "
                f"{radius:.4f}, a growth of {growth:.3g} times over the record), but its "
                f"{m} re-simulation of the record stays finite and near it: the fit goes on; "
                "if it fails, add some structural_damping to the start")
        before.append(y)
    return before, warned


def _initial_guess(init, exps, params, spec, lo, hi):
    """The log-parameter start ``z`` and the modal start's record (``None`` without one):
    zero (the given parameters) for ``init="start"``, else fitted to the measured modes."""
    z, modes_info = np.zeros(len(spec)), None
    if init != "start":
        from .identification import modal_start

        free = [k for k, p in enumerate(spec) if p.field not in _NO_FREQUENCY]
        try:
            z, modes_info = modal_start(exps, lambda zz: _apply(params, spec, zz), free, lo, hi)
        except ParameterError:
            if init == "modes":
                raise
        if modes_info is not None:
            # a structural damping fitted from zero has no effect to follow at its floor:
            # start it at 1 % damping of the lowest measured mode (zeta = c w / 2)
            f1 = min(float(m[0]) for m in modes_info["measured"] if m.size)
            for k, p in enumerate(spec):
                if p.field == "structural_damping" and _value(p, params) == 0.0:
                    c = 2 * 0.01 / (2 * math.pi * f1)
                    z[k] = float(np.clip(math.log(c / ZERO_START[p.field]), lo[k], hi[k]))
    return z, modes_info


#: A start's re-simulation that strays from the record by more than this many times the
#: record's own range in a channel has left it (diverged, or a limit cycle of a mode the
#: loop does not hold): the fit would have no gradient to follow.
RUNAWAY = 10.0


def _runaway(y: np.ndarray | None, d: np.ndarray, names: tuple[str, ...], *,
             loose: bool = False) -> str:
    """Why a start's re-simulation ``y`` has left the record ``d`` ("" if it has not).

    ``loose`` (an open-loop replay): only a state that is not finite or beyond 1e6 times the
    record's largest value counts.
    """
    if y is None or not np.all(np.isfinite(y)):
        return "the simulated state does not stay finite over the record"
    if loose:
        big = float(np.max(np.abs(y)))
        limit = 1e6 * max(float(np.max(np.abs(d))), 1e-12)
        return "" if big <= limit else (f"it reaches {big:.3g}, beyond 1e6 times the record's "
                                        "largest value")
    span = np.ptp(d, axis=0)
    allowed = RUNAWAY * np.maximum(span, 1e-12 * max(float(np.max(np.abs(d))), 1.0))
    excess = np.max(np.abs(y - d), axis=0) / allowed
    k = int(np.argmax(excess))
    if excess[k] <= 1.0:
        return ""
    return (f"its {names[k]} strays {float(np.max(np.abs(y[:, k] - d[:, k]))):.3g} from the "
            f"record, more than {RUNAWAY:g} times the record's range {float(span[k]):.3g}")


def _next_step(exps, models) -> str:
    """What to try after a fit that does not explain its data, for the records it had."""
    open_loop = [e.source for e in exps if isinstance(e, Experiment) and not e.closed_loop]
    if open_loop:
        return (f"{', '.join(open_loop)} replayed its measured torques open loop, which "
                "drifts through the rigid modes (two integrators per joint) away from any "
                "record longer than a moment: give the reference (columns phi_ref, beta_ref) "
                "and the controller that ran it (--gains) so the loop is re-simulated, fit a "
                "frequency response, or start nearer the arm")
    linear = [e.source for e, m in zip(exps, models) if m == "linear"]
    hint = (f" ({', '.join(linear)} used the linear model: a reference given as a maneuver "
            "or a set-point step is re-simulated on the nonlinear arm)") if linear else ""
    return ("the fit stopped in a wrong minimum or the model cannot follow the record"
            f"{hint}: start nearer the arm (init='modes', or values from a frequency response "
            "fit), fit a frequency response first, add structural_damping to the start, or "
            "give the noise of each sensor (noise=) if the record's is underestimated")


def _uncertainty(spec, params, fitted, Jw, z, lo, hi):
    k = len(spec)
    norms = np.linalg.norm(Jw, axis=0)
    effect = norms > 1e-9 * max(norms.max(), 1e-300)
    cov = np.full((k, k), np.nan)
    idx = np.flatnonzero(effect)
    if idx.size:
        Jn = Jw[:, idx] / norms[idx]
        cn = np.linalg.pinv(Jn.T @ Jn, rcond=1e-12)
        cov[np.ix_(idx, idx)] = cn / np.outer(norms[idx], norms[idx])
    sd = np.sqrt(np.where(np.isfinite(np.diag(cov)), np.abs(np.diag(cov)), np.inf))
    corr = cov / np.outer(sd, sd)
    statements = []
    ident = effect.copy()
    for i in range(k):
        if not effect[i]:
            statements.append(f"{spec[i].name} is not identifiable: it has no effect on the "
                              "measured responses")
    for i in range(k):
        for j in range(i + 1, k):
            # strongly correlated estimates that are each still precise (one experiment pins
            # a combination, another the rest) are identified; the pair is not separable
            # when the correlation leaves either one uncertain
            if (effect[i] and effect[j] and abs(corr[i, j]) > CORRELATION_LIMIT
                    and max(sd[i], sd[j]) > SEPARATION_LIMIT):
                ident[i] = ident[j] = False
                statements.append(f"{spec[i].name} and {spec[j].name} are not separately "
                                  f"identifiable from these experiments (correlation "
                                  f"{corr[i, j]:+.3f}); fix one or add an experiment that "
                                  "separates them")
    for i in range(k):
        if effect[i] and ident[i] and sd[i] > UNCERTAINTY_LIMIT:
            ident[i] = False
            statements.append(f"{spec[i].name} is not identifiable: its estimate is uncertain "
                              f"by a factor {math.exp(min(sd[i], 50)):.3g}")
        if ident[i] and (z[i] <= lo[i] + 1e-6 or z[i] >= hi[i] - 1e-6):
            statements.append(f"{spec[i].name} ended on a bound; widen bounds or span")
    out = []
    for i, p in enumerate(spec):
        v = _value(p, fitted)
        s = sd[i] if ident[i] else math.inf
        ci = (v * math.exp(-1.96 * s), v * math.exp(1.96 * s)) if math.isfinite(s) else (
            0.0, math.inf)
        out.append(FittedParameter(name=p.name, start=_value(p, _apply(params, spec, 0 * z)),
                                   value=v, std_error=v * s if math.isfinite(s) else math.inf,
                                   ci95=ci, identifiable=bool(ident[i])))
    return tuple(out), corr, tuple(statements)
