r"""Linear model predictive control with the torque limits as a design input.

At every sample the controller solves, on the zero-order-hold discretisation of the arm's
linearisation at a pose (optionally a modal truncation of it), the quadratic program

.. math::

    \min_{\Delta u_0 \dots \Delta u_{N-1}} \;
        \sum_{k=0}^{N-1} \left( e_k^T Q e_k + \Delta u_k^T R \Delta u_k
        + 2 e_k^T N \Delta u_k \right) + e_N^T P e_N
    \quad \text{s.t.} \quad e_{k+1} = A e_k + B \Delta u_k, \quad
    |u_{ref} + \Delta u_k| \le \tau_{max}, \quad
    |u_k - u_{k-1}| \le \dot\tau_{max} T

with ``e`` the design state's deviation from the reference (the maneuver's angles and
rates held over the horizon, zero deflection) and ``u_ref`` the torque at the reference
(zero in the horizontal plane). ``P`` is the solution of the discrete Riccati equation
of the same weights, so with no limit active the first move is the discrete LQR's,
``Delta u_0 = -K e_0``, whatever the horizon: :meth:`MPCController.unconstrained` is that
law and :func:`flexctl.analyze` analyses it (the linear loop the MPC is while no limit
acts; a limit that acts is outside any linear analysis).

The program is condensed (the states eliminated): ``2 N`` torque moves, a dense Hessian
built once, a linear term ``F e_0`` per sample, box bounds on the moves and, with a rate
limit, ``2 N`` difference rows whose first bound moves with the last torque. It is
solved by DAQP (a dual active-set solver for small dense programs, warm-started from the
last sample's active set) or OSQP (ADMM, warm-started), from the ``mpc`` extra
(``pip install flexctl[mpc]``).

A solve that does not return an optimal point is not hidden: the torque of that sample
is the fallback law :data:`FALLBACK` (the unconstrained LQR's torque clipped to the
limits), and the counts of solves, solver iterations and fallbacks are part of the
controller's state, so :func:`flexctl.simulate` reports them in ``result.info["mpc"]``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..errors import DesignError, MissingExtraError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import INPUT_NAMES, linearize
from ..sim.controllers import Controller, Reference, as_pair, check_sample_time, reference_state
from .laws import LinearLaw
from .lqg import LQGController, checked_matrix, design_lqg
from .lti import linear_law
from .riccati import check_detectable, solve_riccati
from .sensors import Sensors
from .state_feedback import (
    DESIGN_OUTPUTS,
    LQRController,
    LQRWeights,
    named_matrix,
    read_named_matrix,
)

__all__ = ["MPCController", "design_mpc", "SOLVERS", "FALLBACK",
           "TERMINALS", "RUN_COUNTERS", "LOOKAHEAD_HOLD"]

#: QP solvers, in the order tried when none is named.
SOLVERS = ("daqp", "osqp")
#: Terminal costs: the LQR's Riccati solution, or the stage weight ``Q`` alone.
TERMINALS = ("lqr", "none")
#: The law of a sample whose QP is not solved to optimality.
FALLBACK = "lqr_clipped"
#: The run counters at the end of the MPC's internal state.
RUN_COUNTERS = ("mpc_solves", "mpc_iterations", "mpc_max_iterations", "mpc_fallbacks")
#: A 20-move blocking that looks 0.512 s ahead at 2 ms: four moves each held 1, 2, 6, 15
#: and 40 samples (the fine moves first, where the receding horizon applies them).
LOOKAHEAD_HOLD = (1,) * 4 + (2,) * 4 + (6,) * 4 + (15,) * 4 + (40,) * 4
#: Default measurement noise variance (rad^2) of the Kalman filter for noiseless sensors.
DEFAULT_RN = 1e-8


def check_hold(hold: Any, horizon: int) -> tuple[int, ...]:
    """Samples each of the ``horizon`` moves is held: an int for all, or one per move."""
    if hold is None:
        return (1,) * horizon
    if isinstance(hold, (int, np.integer)) and not isinstance(hold, bool):
        hold = (int(hold),) * horizon
    try:
        out = tuple(hold)
    except TypeError:
        out = ()
    ok = len(out) == horizon and all(
        isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1 for v in out)
    if not ok:
        raise ParameterError(f"hold must be an integer >= 1 or {horizon} of them (samples per "
                             f"move); got {hold!r}")
    return tuple(int(v) for v in out)


def import_solver(name: str):
    """The QP solver module ``name`` (``"daqp"`` or ``"osqp"``), or a one-line error."""
    if name not in SOLVERS:
        raise ParameterError(f"solver must be one of {SOLVERS}; got {name!r}")
    try:
        return importlib.import_module(name)
    except ImportError:
        raise MissingExtraError(f"the MPC needs the QP solver {name}: pip install "
                                f"'flexctl[mpc]' (or pip install {name})") from None


def default_solver() -> str:
    """The first installed solver of :data:`SOLVERS`, or a one-line error naming the extra."""
    for name in SOLVERS:
        try:
            importlib.import_module(name)
            return name
        except ImportError:
            continue
    raise MissingExtraError("the MPC needs a QP solver (daqp or osqp): pip install "
                            "'flexctl[mpc]'")


class CondensedQP:
    """The condensed program of an :class:`MPCController`, built once, solved per sample.

    ``solver`` overrides the controller's (the C export sets OSQP up on the program).
    """

    def __init__(self, c: MPCController, solver: str | None = None) -> None:
        A, B, Q, R, N, P = c.A, c.B, c.Q, c.R, c.N, c.P
        n, h = A.shape[0], c.horizon
        nv = 2 * h
        # e_k = Phi_k e_0 + G_k U over the prediction, U = (du_0 .. du_(h-1)) the moves, move
        # j held for hold[j] samples; the stage cost summed sample by sample:
        # J = sum_k e_k'Q e_k + du_k'R du_k + 2 e_k'N du_k + e_Np'P e_Np = 1/2 U'H U + (F e_0)'U
        H = np.zeros((nv, nv))
        Fm = np.zeros((nv, n))
        Gk, Phik = np.zeros((n, nv)), np.eye(n)
        for j, length in enumerate(c.hold):
            Sk = np.zeros((2, nv))
            Sk[:, 2 * j:2 * j + 2] = np.eye(2)  # du_k = S_k U while move j is held
            for _ in range(length):
                GN = Gk.T @ N @ Sk
                H += Gk.T @ Q @ Gk + Sk.T @ R @ Sk + GN + GN.T
                Fm += Gk.T @ Q @ Phik + Sk.T @ N.T @ Phik
                Gk, Phik = A @ Gk + B @ Sk, A @ Phik  # e_(k+1) = A e_k + B du_k
        H += Gk.T @ P @ Gk
        Fm += Gk.T @ P @ Phik
        self.H = H + H.T  # 2 (sym part): the Hessian of 1/2 U'H U
        self.F = 2.0 * Fm
        self.nv, self.rate = nv, c.rate_limit is not None
        self.lim = np.tile(c.torque_limit, h)
        if self.rate:  # rows: du_0, du_k - du_(k-1)
            D = np.eye(nv) - np.eye(nv, k=-2)
            self.D, self.step = D, np.tile(c.rate_limit * c.sample_time, h)
        else:
            self.D, self.step = np.zeros((0, nv)), np.zeros(0)
        self.solver = c.solver if solver is None else solver
        self.module = import_solver(self.solver)
        self._setup = False

    def bounds(self, u_ref: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds: the moves' box, then the rate rows (if any)."""
        ur = np.tile(u_ref, self.nv // 2)
        lo, hi = -self.lim - ur, self.lim - ur
        if self.rate:
            off = np.zeros(self.nv)
            off[:2] = u_prev - u_ref  # du_0 - (u_prev - u_ref) within the first step
            lo, hi = np.concatenate((lo, off - self.step)), np.concatenate((hi, off + self.step))
        return lo, hi

    def A_osqp(self):
        """The constraint matrix of OSQP's form ``l <= A U <= u``: the moves, the rate rows."""
        import scipy.sparse as sp

        return sp.csc_matrix(np.vstack((np.eye(self.nv), self.D)))

    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray | None, int]:
        """The optimal moves (``None`` if the solver did not reach an optimum), iterations."""
        if self.solver == "daqp":
            if not self._setup:
                self.model = self.module.Model()
                self.model.setup(self.H, f, self.D, hi, lo)
                self._setup = True
            else:
                self.model.update(f=f, bupper=hi, blower=lo)
            x, _, flag, info = self.model.solve()
            return (np.array(x) if flag > 0 else None), int(info["iterations"])
        import scipy.sparse as sp

        if not self._setup:
            self.model = self.module.OSQP()
            self.model.setup(sp.triu(sp.csc_matrix(self.H), format="csc"), f, self.A_osqp(),
                             lo, hi, verbose=False, warm_starting=True, eps_abs=1e-7, eps_rel=1e-7,
                             polishing=True, max_iter=20000)
            self._setup = True
        else:
            self.model.update(q=f, l=lo, u=hi)
        res = self.model.solve(raise_error=False)
        ok = res.info.status_val == 1  # OSQP_SOLVED (inaccurate solves fall back)
        return (np.array(res.x) if ok else None), int(res.info.iter)


@dataclass(frozen=True, eq=False, kw_only=True)
class MPCController(Controller):
    r"""Sampled linear MPC on a discrete design model of the arm (see the module).

    Build it with :func:`design_mpc`. The torque at sample k is ``u_ref + du_0`` of the
    program's solution, clipped to the limits (a no-op up to the solver's tolerance).

    Parameters
    ----------
    A : ndarray, shape (n_d, n_d)
    B : ndarray, shape (n_d, 2)
        Zero-order-hold model of the design states at ``sample_time``.
    T : ndarray, shape (n_d, n_x)
        Design states from the arm's state deviation, ``e = T (x - x_ref)`` (the identity
        without a reduced design model).
    Q : ndarray, shape (n_d, n_d)
    R : ndarray, shape (2, 2)
    N : ndarray, shape (n_d, 2)
        Per-sample weights.
    P : ndarray, shape (n_d, n_d)
        Terminal weight (the discrete Riccati solution with ``terminal="lqr"``).
    K : ndarray, shape (2, n_d)
        The discrete LQR gain of the same weights (the unconstrained law, the fallback).
    design_states : tuple of str
        Names of the design states.
    state_labels : tuple of str
        The arm's states ``T`` reads.
    sample_time : float
        In s.
    horizon : int
        Number of torque moves ``N`` the program chooses.
    torque_limit : ndarray, shape (2,)
        ``|tau_k| <= torque_limit_k`` in N m.
    hold : tuple of int
        Samples each move is held over the prediction (move blocking), one per move; the
        prediction covers ``sum(hold)`` samples. All 1 (the default): ``N`` samples.
    rate_limit : ndarray, shape (2,), optional
        ``|tau_k[j] - tau_k[j-1]| <= rate_limit_k T`` in N m/s.
    u0 : ndarray, shape (2,)
        Torque at the design pose in N m (zero in the horizontal plane).
    pose : (float, float)
        Design pose (phi, beta) in rad.
    estimator : LQGController, optional
        The Kalman filter (and the gain ``K T``) of the LQG on the measured signals; the
        MPC then starts from its current estimate ``xhat[k|k]``. ``None``: full state.
    solver : {"daqp", "osqp"}
    terminal : {"lqr", "none"}
        How ``P`` was chosen (carried, not used).
    weights : LQRWeights, optional
        The design weights, carried into gains files.

    Notes
    -----
    The program and the solver's workspace are built once per controller object, on the
    first run, and warm-start each solve from the last: run one simulation at a time per
    object (a pickled copy, as a process pool makes, builds its own).

    Internal state ``xc``: with an estimator ``(xhat[k|k-1], tau[k-1])`` as the LQG's,
    else ``tau[k-1]``; then :data:`RUN_COUNTERS` (solves, total and largest solver
    iterations, fallbacks so far).
    """

    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: np.ndarray
    P: np.ndarray
    K: np.ndarray
    design_states: tuple[str, ...]
    state_labels: tuple[str, ...]
    sample_time: float
    horizon: int
    torque_limit: np.ndarray
    hold: tuple[int, ...] | None = None
    rate_limit: np.ndarray | None = None
    u0: np.ndarray | None = None
    pose: tuple[float, float] = (0.0, 0.0)
    estimator: LQGController | None = None
    solver: str = "daqp"
    terminal: str = "lqr"
    weights: Any = None
    kind = "mpc"
    compiled_plant = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        ts = check_sample_time(self.sample_time)
        if ts is None:
            raise ParameterError("an MPC is sampled: sample_time must be a positive number")
        set_(self, "sample_time", ts)
        h = self.horizon
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1:
            raise ParameterError(f"horizon must be an integer >= 1 (samples); got {h!r}")
        set_(self, "horizon", int(h))
        set_(self, "hold", check_hold(self.hold, int(h)))
        ds, sl = tuple(self.design_states), tuple(self.state_labels)
        n, nx = len(ds), len(sl)
        for name, shape in (("A", (n, n)), ("B", (n, 2)), ("T", (n, nx)), ("Q", (n, n)),
                            ("R", (2, 2)), ("N", (n, 2)), ("P", (n, n)), ("K", (2, n))):
            set_(self, name, checked_matrix(name, getattr(self, name), shape))
        set_(self, "design_states", ds)
        set_(self, "state_labels", sl)
        for name, unit in (("torque_limit", "N m"), ("rate_limit", "N m/s")):
            value = getattr(self, name)
            if value is None and name == "rate_limit":  # only the rate limit is optional
                continue
            pair = as_pair(name, value)
            if np.any(pair <= 0) or not np.all(np.isfinite(pair)):
                raise ParameterError(f"{name} must be finite and > 0 ({unit}); got {value!r}")
            pair.setflags(write=False)
            set_(self, name, pair)
        u0 = np.zeros(2) if self.u0 is None else np.array(self.u0, dtype=float).reshape(-1)
        if u0.shape != (2,) or not np.all(np.isfinite(u0)):
            raise ParameterError(f"u0 must be a finite pair (N m); got {self.u0!r}")
        if np.any(np.abs(u0) > self.torque_limit):
            raise ParameterError(f"the design pose needs the torque {u0} N m, beyond the "
                                 f"limit {self.torque_limit} N m")
        u0.setflags(write=False)
        set_(self, "u0", u0)
        pose = tuple(float(v) for v in np.asarray(self.pose, dtype=float).reshape(-1))
        if len(pose) != 2 or not np.all(np.isfinite(pose)):
            raise ParameterError(f"pose must be a finite pair (phi, beta) in rad; got "
                                 f"{self.pose!r}")
        set_(self, "pose", pose)
        if self.estimator is not None:
            if not isinstance(self.estimator, LQGController):
                raise ParameterError(f"estimator must be an LQGController or None; got "
                                     f"{type(self.estimator).__name__}")
            if self.estimator.sample_time != ts or self.estimator.form != "current":
                raise ParameterError("the estimator must be a sampled LQG in the current form "
                                     f"at sample_time {ts:g} s")
            if self.estimator.observer.states != sl:
                raise ParameterError("the estimator's states differ from state_labels")
        if self.solver not in SOLVERS:
            raise ParameterError(f"solver must be one of {SOLVERS}; got {self.solver!r}")
        if self.terminal not in TERMINALS:
            raise ParameterError(f"terminal must be one of {TERMINALS}; got {self.terminal!r}")
        if self.weights is not None and not isinstance(self.weights, LQRWeights):
            raise ParameterError(f"weights must be LQRWeights or None; got "
                                 f"{type(self.weights).__name__}")

    def __repr__(self) -> str:
        rate = "" if self.rate_limit is None else f", rate limit {self.rate_limit.tolist()} N m/s"
        est = "full state" if self.estimator is None else (
            f"Kalman filter on {self.estimator.sensors.outputs}")
        return (f"MPCController({len(self.design_states)} design states, horizon "
                f"{self.horizon}, sample_time={self.sample_time:g} s, torque limit "
                f"{self.torque_limit.tolist()} N m{rate}, {est}, {self.solver})")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MPCController) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def __getstate__(self) -> dict[str, Any]:
        """The fields without the solver workspace (rebuilt on first use), for pickling."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_qp_cache", "_last")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # --------------------------------------------------------------- the law
    @property
    def K_full(self) -> np.ndarray:
        """The unconstrained gain on the arm's states, ``K T``, shape (2, n_x)."""
        return self.K @ self.T

    @property
    def design_pose(self) -> tuple[float, float]:
        """(phi, beta) in rad of the linearisation."""
        return self.pose

    def unconstrained(self) -> LQRController | LQGController:
        """The law the MPC is while no limit is active: the discrete LQR ``u0 - K T (x -
        x_ref)`` (on the Kalman estimate with ``measured``). With ``terminal="lqr"`` the
        first move of the program equals it exactly whatever the horizon."""
        if self.estimator is not None:
            return self.estimator
        return LQRController(K=self.K_full, state_labels=self.state_labels,
                             sample_time=self.sample_time, u0=self.u0)

    def linear_law(self, model) -> LinearLaw:
        """The unconstrained law's linearisation for :func:`flexctl.analyze` (see
        :meth:`unconstrained`): what the analysis says holds while no limit is active."""
        return linear_law(model, self.unconstrained())

    def _qp(self) -> CondensedQP:
        qp = self.__dict__.get("_qp_cache")
        if qp is None:
            qp = CondensedQP(self)
            self.__dict__["_qp_cache"] = qp
        return qp

    def _check(self, arm: FlexibleArm) -> None:
        if tuple(arm.state_names) != self.state_labels:
            raise ParameterError(f"the MPC was designed for states {self.state_labels[:3]}... "
                                 f"({len(self.state_labels)}); the arm has {arm.n_x}")

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        self._check(arm)
        self._qp()  # build the program (and import the solver) before the run
        self.__dict__["_last"] = None
        if self.estimator is not None:
            head = self.estimator.initial_state(arm, x0)
        else:
            head = self.u0.copy()
        return np.concatenate((head, np.zeros(len(RUN_COUNTERS))))

    def _reference(self, arm: FlexibleArm, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        th, dth = ref[0], ref[1]
        if arm.g != 0.0:
            return reference_state(arm, np.asarray(th), np.asarray(dth))
        return arm.pose_state(th[0], th[1], dth[0], dth[1]), self.u0

    def _estimate(self, arm, t, xc, x) -> tuple[np.ndarray, np.ndarray]:
        """The state the program starts from and the torque of the last interval."""
        if self.estimator is None:
            return x, xc[:2]
        xp, u_prev, y = self.estimator._read(arm, t, xc, x)
        return self.estimator.observer.correct(xp, y, u_prev), u_prev  # x[k|k]

    def step(self, arm: FlexibleArm, t: float, xc: np.ndarray, x: np.ndarray, ref: Reference
             ) -> tuple[np.ndarray, int, bool, np.ndarray]:
        """One MPC step: ``(tau, iterations, solved, x_hat)`` at sample time ``t``.

        ``solved`` is False when the solver did not return an optimum; ``tau`` is then
        the :data:`FALLBACK` law's. Cached for the same arguments (``output`` and
        ``update`` of one sample solve once).
        """
        key = (t, x.tobytes(), xc.tobytes())
        last = self.__dict__.get("_last")
        if last is not None and last[0] == key:
            return last[1]
        x_hat, u_prev = self._estimate(arm, t, xc, x)
        x_ref, u_ref = self._reference(arm, ref)
        e0 = self.T @ (x_hat - x_ref)
        qp = self._qp()
        lo, hi = qp.bounds(u_ref, u_prev)
        du, iters = qp.solve(qp.F @ e0, lo, hi)
        solved = du is not None
        tau = u_ref + (du[:2] if solved else -self.K @ e0)
        lim = self.torque_limit
        if self.rate_limit is not None:  # the window the rate leaves, inside the box
            step = self.rate_limit * self.sample_time
            lo_t, hi_t = np.maximum(-lim, u_prev - step), np.minimum(lim, u_prev + step)
            tau = np.minimum(np.maximum(tau, lo_t), hi_t)
        tau = np.clip(tau, -lim, lim)
        out = (tau, iters, solved, x_hat)
        self.__dict__["_last"] = (key, out)
        return out

    def output(self, arm, t, xc, x, ref):
        return self.step(arm, t, xc, x, ref)[0].copy()

    def update(self, arm, t, xc, x, ref, tau):
        _, iters, solved, x_hat = self.step(arm, t, xc, x, ref)
        c = xc[-len(RUN_COUNTERS):]
        counters = np.array([c[0] + 1, c[1] + iters, max(c[2], iters), c[3] + (not solved)])
        tau = np.asarray(tau, dtype=float)
        if self.estimator is None:
            return np.concatenate((tau, counters))
        x_next = self.estimator.observer.predict(x_hat, tau)  # x[k+1|k] = Ad x[k|k] + Bd u
        return np.concatenate((x_next, tau, counters))

    def run_info(self, xc: np.ndarray) -> dict[str, Any]:
        """The solver's record of a run from the final internal state (see the module)."""
        c = np.asarray(xc, dtype=float)[-len(RUN_COUNTERS):]
        solves = int(c[0])
        return {"mpc": {"solver": self.solver, "solves": solves, "iterations": int(c[1]),
                        "mean_iterations": float(c[1] / solves) if solves else 0.0,
                        "max_iterations": int(c[2]), "fallbacks": int(c[3]),
                        "fallback_law": FALLBACK}}

    def law_description(self) -> dict[str, Any]:
        """The ``law`` section of a gains file."""
        measured = (list(self.state_labels) if self.estimator is None
                    else list(self.estimator.sensors.outputs))
        rate = ("" if self.rate_limit is None
                else ", |u_k - u_(k-1)| <= rate_limit T (u_(-1) = tau_prev)")
        return {
            "summary": "tau = u_ref + du_0 of min sum_k e_k'Q e_k + du_k'R du_k + 2 e_k'N du_k "
                       "+ e_N'P e_N, e_(k+1) = A e_k + B du_k, |u_ref + du_k| <= torque_limit"
                       + rate,
            "state": (["xhat"] if self.estimator is not None else []) + ["tau_prev"]
            + list(RUN_COUNTERS),
            "measured": measured,
            "steps": (["xhat = Kalman filter correction (as the LQG's estimator)"]
                      if self.estimator is not None else ["xhat = x"])
            + ["x_ref = reference angles and rates at zero deflection; u_ref = u0",
               "e_0 = T (xhat - x_ref)",
               "solve the QP: H = 2 (G'Qb G + Rb + G'Nb + Nb'G), f = 2 (G'Qb + Nb') Phi e_0",
               f"if not solved: du_0 = -K e_0 ({FALLBACK})",
               "tau = clip(u_ref + du_0, limits)"]
            + (["xhat = Ad xhat + Bd tau (prediction)"] if self.estimator is not None else [])
            + ["tau_prev = tau"],
            "initial_state": "tau_prev = u0, counters 0",
            "notes": f"horizon {self.horizon} samples, solver {self.solver}; without active "
                     "limits the law is the discrete LQR -K T (x - x_ref)",
        }

    # ------------------------------------------------------------------ data
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: the design model, weights and gain as named matrices,
        limits, horizon, solver and the estimator (the LQG's description) if any."""
        d, s, u = self.design_states, self.state_labels, INPUT_NAMES
        gains = {"A": named_matrix(self.A, d, d), "B": named_matrix(self.B, d, u),
                 "T": named_matrix(self.T, d, s), "Q": named_matrix(self.Q, d, d),
                 "R": named_matrix(self.R, u, u), "N": named_matrix(self.N, d, u),
                 "P": named_matrix(self.P, d, d), "K": named_matrix(self.K, u, d)}
        return {"kind": self.kind, "sample_time": self.sample_time, "gains": gains,
                "estimator": None if self.estimator is None else self.estimator.to_dict(),
                "horizon": self.horizon, "hold": list(self.hold),
                "torque_limit": self.torque_limit.tolist(),
                "rate_limit": None if self.rate_limit is None else self.rate_limit.tolist(),
                "u0": self.u0.tolist(), "pose": list(self.pose), "solver": self.solver,
                "terminal": self.terminal}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MPCController:
        """Inverse of :meth:`to_dict`; missing, unknown or mismatched entries raise."""
        keys = {"kind", "sample_time", "gains", "horizon", "hold", "torque_limit",
                "rate_limit", "u0", "pose", "solver", "terminal"}
        if not isinstance(data, dict):
            raise ParameterError(f"MPC description must be a mapping; got {type(data).__name__}")
        if data.get("kind") != "mpc":
            raise ParameterError(f"MPC description has kind {data.get('kind')!r}, expected 'mpc'")
        wrong = sorted((keys ^ set(data)) - {"estimator"})
        if wrong:
            raise ParameterError(f"MPC description has missing/unknown key(s) {wrong}")
        g = data["gains"]
        names = ("A", "B", "T", "Q", "R", "N", "P", "K")
        if not isinstance(g, dict) or set(g) != set(names):
            raise ParameterError(f"MPC gains must be {', '.join(names)}")
        mats = {}
        for k in names:
            mats[k], rows, cols = read_named_matrix(f"gains.{k}", g[k])
        d, s = tuple(g["A"]["rows"]), tuple(g["T"]["cols"])
        est = data.get("estimator")
        return cls(**mats, design_states=d, state_labels=s, sample_time=data["sample_time"],
                   horizon=data["horizon"], hold=data["hold"], torque_limit=data["torque_limit"],
                   rate_limit=data["rate_limit"], u0=data["u0"], pose=data["pose"],
                   estimator=None if est is None else LQGController.from_dict(est),
                   solver=data["solver"], terminal=data["terminal"])


def design_model(sys: ct.StateSpace, design_modes: int | None
                  ) -> tuple[ct.StateSpace, np.ndarray, np.ndarray]:
    """``(model, T, V)``: the (modally truncated) continuous model, e = T x, x ~ V e."""
    n = sys.nstates
    if design_modes is None:
        return sys, np.eye(n), np.eye(n)
    if isinstance(design_modes, bool) or not isinstance(design_modes, (int, np.integer)) \
            or design_modes < 0:
        raise ParameterError(f"design_modes must be an integer >= 0 or None; got "
                             f"{design_modes!r}")
    from ..model.modal import modal_truncation

    k = 2 * int(design_modes)
    n_flex = (n - 4) // 2
    if k >= n_flex:
        return sys, np.eye(n), np.eye(n)
    red = modal_truncation(sys, k)
    T, V = np.real_if_close(red.to_reduced), np.real_if_close(red.to_full)
    if np.iscomplexobj(T) or np.iscomplexobj(V):
        raise DesignError("the modal truncation is not real; choose another design_modes")
    return red.sys, np.asarray(T, float), np.asarray(V, float)


def design_mpc(
    arm: FlexibleArm,
    pose: tuple[float, float],
    *,
    sample_time: float,
    horizon: int,
    weights: LQRWeights | None,
    torque_limit: float | tuple[float, float],
    rate_limit: float | tuple[float, float] | None = None,
    design_modes: int | None = None,
    terminal: str = "lqr",
    measured: Sensors | tuple[str, ...] | None = None,
    hold: int | tuple[int, ...] | None = None,
    solver: str | None = None,
    process_noise: float = 1e-3,
) -> MPCController:
    """Linear MPC of the arm about ``pose`` with box limits on the torques (and their rates).

    Parameters
    ----------
    arm : FlexibleArm
        The arm, linearised at ``pose`` (outputs :data:`~flexctl.design.lqr.DESIGN_OUTPUTS`).
    pose : (float, float)
        (phi, beta) in rad of the linearisation.
    sample_time : float
        In s (zero-order hold).
    horizon : int
        Prediction horizon in samples (>= 1).
    weights : LQRWeights or None
        Stage weights, applied per sample as :func:`flexctl.design_lqr` does with
        ``cost="per-sample"``; ``None`` for the presets.
    torque_limit : float or (float, float)
        ``|tau_k| <= torque_limit_k`` in N m (> 0).
    rate_limit : float or (float, float), optional
        ``|d tau_k / dt| <= rate_limit_k`` in N m/s, as a limit on the change between
        samples.
    design_modes : int, optional
        Design on a modal truncation of the linear model keeping the rigid modes and the
        ``2 design_modes`` lowest flexible modes (about ``design_modes`` per link,
        :func:`flexctl.modal_truncation`); ``None``: the full model.
    terminal : {"lqr", "none"}
        Terminal weight: the discrete LQR's Riccati solution (the unconstrained law is
        then the LQR, and a short horizon is stable) or the stage weight ``Q``.
    measured : Sensors or tuple of str, optional
        Estimate the state with the LQG's Kalman filter (:func:`flexctl.design_lqg`,
        current form) on these sensors (encoder names such as ``("phi", "gamma")``
        build a :class:`~flexctl.design.sensors.Sensors`); noiseless sensors get the
        measurement variance :data:`DEFAULT_RN`. ``None``: full-state feedback.
    hold : int or tuple of int, optional
        Move blocking: the samples each of the ``horizon`` moves is held over the
        prediction (one int for all, or one per move), so a few moves look far ahead at
        the cost of a program of the same size; ``None``: one sample each, the plain MPC
        whose unconstrained first move is the LQR's.
    solver : {"daqp", "osqp"}, optional
        QP solver; the first installed one by default (DAQP is about ten times faster on
        these small dense programs).
    process_noise : float
        The Kalman filter's process noise ``Qn`` (with ``measured``).

    Returns
    -------
    MPCController

    Raises
    ------
    MissingExtraError
        If no QP solver is installed (``pip install 'flexctl[mpc]'``).
    DesignError
        If the weights leave a mode undetectable or the Riccati equation has no
        stabilising solution.
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    ts = check_sample_time(sample_time)
    if ts is None:
        raise ParameterError("an MPC is sampled: give sample_time in s")
    weights = LQRWeights() if weights is None else weights
    if not isinstance(weights, LQRWeights):
        raise ParameterError(f"weights must be LQRWeights or None; got {type(weights).__name__}")
    if terminal not in TERMINALS:
        raise ParameterError(f"terminal must be one of {TERMINALS}; got {terminal!r}")
    solver = default_solver() if solver is None else solver
    import_solver(solver)
    if measured is not None and not isinstance(measured, Sensors):
        measured = Sensors(encoders=tuple(measured))
    outputs = DESIGN_OUTPUTS + (() if measured is None else tuple(
        s for s in measured.outputs if s not in DESIGN_OUTPUTS))
    sys = linearize(arm, *pose, outputs=outputs)
    Q, R, N = weights.matrices(sys)
    red, T, V = design_model(sys, design_modes)
    Qd, Nd = V.T @ Q @ V, V.T @ N
    Qd = 0.5 * (Qd + Qd.T)
    plant = ct.c2d(red, ts, method="zoh")
    check_detectable(plant.A, plant.B, Qd, R, Nd, state_labels=plant.state_labels,
                     sample_time=ts)
    try:
        K, S, _ = solve_riccati(plant, Qd, R, Nd)
    except (ValueError, np.linalg.LinAlgError, ct.ControlArgument) as exc:
        raise DesignError(f"the MPC's terminal LQR failed ({exc})") from exc
    K, S = np.asarray(K), np.asarray(S)
    P = S if terminal == "lqr" else Qd
    u0 = np.asarray(sys.operating_point.u0, dtype=float)
    estimator = None
    if measured is not None:
        Rn = measured.covariance
        if np.any(np.diag(Rn) <= 0):
            Rn = np.diag(np.where(np.diag(Rn) > 0, np.diag(Rn), DEFAULT_RN))
        estimator = design_lqg(sys, K @ T, sensors=measured, sample_time=ts, Qn=process_noise,
                               Rn=Rn, form="current")
    return MPCController(A=plant.A, B=plant.B, T=T, Q=Qd, R=R, N=Nd, P=P, K=K,
                         design_states=tuple(red.state_labels),
                         state_labels=tuple(sys.state_labels), sample_time=ts,
                         horizon=horizon, hold=hold, torque_limit=torque_limit,
                         rate_limit=rate_limit,
                         u0=u0, pose=pose, estimator=estimator, solver=solver,
                         terminal=terminal, weights=weights)
