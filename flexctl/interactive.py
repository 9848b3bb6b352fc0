"""Interactive tuning in Jupyter: sliders for PD, LQR, estimator and shaper, live responses.

:func:`tune` builds a :class:`TuningPanel`: sliders for the PD's rigid
bandwidth and damping, the LQR's Bryson weights (tip error, joint angle, joint
rate, torque), the LQG's own regulator (tip error, torque; its joint weights are the LQR's)
and estimator noise ratio, which start at :func:`flexctl.certified_lqg`'s certified
settings, and the input shaper (beside them, if asked,
the certified H-infinity law of the demo, which no slider moves), and below
them the time responses on the nonlinear plant, the metrics table and a
stability check of the linear closed loop (stable or not, the least damped mode).
A slider move redesigns and re-simulates only the designs it changes (the
linearisation at the pose, the shaper and the other designs' runs are kept) and
updates the figure's lines in place. The full verdict of :func:`flexctl.analyze`
(the sensitivity peak at the plant input, the disk margin) takes a frequency sweep:
it is computed on request (the ``analyze`` button, :meth:`TuningPanel.analyze`), and
a saved gains file carries it. A button saves the chosen design as a gains file.

Needs ipywidgets (``pip install 'flexctl[jupyter]'``); without it :func:`tune`
raises :class:`ImportError` saying so. With ipympl (in the same extra) the figure is its
canvas widget, redrawn after a move; without it the panel shows a PNG after each move.
The panel's logic (:meth:`TuningPanel.update`, :meth:`TuningPanel.save`) runs headless, so
it is tested without a browser.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from .demo import robust_design
from .design.analysis import analyze, undamped_tolerance
from .design.certify import (
    DEFAULT_UNCERTAINTY,
    Certificate,
    Requirements,
    Uncertainty,
    certify,
)
from .design.laws import close_loop, plant_model
from .design.lqg import design_lqg
from .design.lqr import DESIGN_OUTPUTS, LQRWeights, design_lqr
from .design.lti import linear_law
from .design.margins import pole_damping
from .design.robust import CERTIFIED_LQG, damped_design_arm
from .design.sensors import Sensors
from .design.shaping import design_shaper
from .errors import ParameterError
from .io.gains import save_gains
from .model.arm import FlexibleArm
from .model.linearization import linearize
from .sim.comparison import RESIDUAL_WINDOW, Comparison, compare
from .sim.controllers import PD, Controller, Delayed
from .sim.maneuver import Maneuver, maneuver_text

__all__ = ["tune", "TuningPanel", "Latency", "loop_check", "DESIGNS", "SHAPERS"]

#: Design kinds the panel can tune (``"robust"``: the certified H-infinity law of
#: :func:`flexctl.demo.robust_design`, no sliders of its own; needs slycot).
DESIGNS = ("pd", "lqr", "lqg", "robust")
#: Shaper choices (``"none"``: the maneuver as given).
SHAPERS = ("none", "zv", "zvd", "ei")


def _widgets():
    try:
        import ipywidgets
    except ImportError as exc:  # the panel is optional; say how to get it
        raise ImportError("flexctl.interactive.tune needs ipywidgets: "
                          "pip install 'flexctl[jupyter]'") from exc
    return ipywidgets


def _new_figure(figsize: tuple[float, float]):
    """``(figure, live)``: a figure on ipympl's canvas widget when ipympl is installed
    (``live``: it redraws in the notebook on ``draw_idle``, after the move), else a plain
    Matplotlib figure the panel shows as a PNG."""
    try:
        from ipympl.backend_nbagg import Canvas, FigureManager
    except ImportError:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=figsize)
        plt.close(fig)  # shown through the Output widget
        return fig, False
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureManager(Canvas(fig), 0)  # no pyplot: the panel owns the figure
    canvas = fig.canvas
    canvas.toolbar_visible = False
    canvas.header_visible = False
    canvas.footer_visible = False
    canvas.resizable = False
    return fig, True


def _merge(parts: Sequence[Comparison]) -> Comparison:
    """One Comparison of the runs of several single-design comparisons of one maneuver.

    Each row of :func:`flexctl.compare`'s table depends on its own run only, so this is the
    comparison of all the designs at once.
    """
    import pandas as pd

    table = pd.concat([c.table for c in parts])
    table.index.name = "controller"
    last = parts[-1]
    return Comparison(table=table, results={k: r for c in parts for k, r in c.results.items()},
                      maneuver=last.maneuver, torque_limit=last.torque_limit,
                      options=dict(last.options),
                      unbounded={k: v for c in parts for k, v in c.unbounded.items()})


@dataclass(frozen=True)
class Latency:
    """Where the time of one :meth:`TuningPanel.update` went, in s (wall time).

    Attributes
    ----------
    design : float
        Redesigning the designs the move changed (Riccati solves, the PD's gains, the
        shaper the first time a kind is chosen).
    simulate : float
        Re-simulating those designs on the nonlinear plant, with their metrics.
    analyze : float
        The stability check of every design's linear closed loop (its eigenvalues).
    draw : float
        Updating the figure's lines, limits and the table, and asking the canvas to redraw
        (``draw_idle``).
    render : float
        Rasterising the figure for the notebook's output as a PNG (0 headless, and 0 with
        ipympl: the canvas widget draws after the move, outside it).
    total : float
        The whole update.
    changed : tuple of str
        The designs redesigned and re-simulated (the others kept their runs).
    """

    design: float
    simulate: float
    analyze: float
    draw: float
    render: float
    total: float
    changed: tuple[str, ...] = ()

    def __float__(self) -> float:
        return float(self.total)

    def to_dict(self) -> dict[str, float]:
        """The parts and the total in s, by name."""
        return {k: float(getattr(self, k))
                for k in ("design", "simulate", "analyze", "draw", "render", "total")}

    def __str__(self) -> str:
        parts = ", ".join(f"{k} {1e3 * v:.0f}" for k, v in self.to_dict().items()
                          if k != "total" and (v > 0 or k != "render"))
        which = ", ".join(self.changed) if self.changed else "nothing"
        return f"updated in {1e3 * self.total:.0f} ms ({parts} ms; redone: {which})"


def loop_check(arm: FlexibleArm, controller: Controller, pose: tuple[float, float],
               plants: dict | None = None) -> dict[str, Any]:
    """Stability and least damped mode of ``controller``'s linear closed loop at ``pose``.

    The same loop and the same tests as :func:`flexctl.analyze` (its ``stable`` and
    ``least_damped``), without its frequency sweeps (sensitivity peak, margins) and modal
    tables: the eigenvalues of one matrix.

    Parameters
    ----------
    arm : FlexibleArm
    controller : Controller
        A kind :func:`flexctl.analyze` takes (PD, LQR, LQG, continuous or sampled).
    pose : (float, float)
        (phi, beta) in rad of the linear model.
    plants : dict, optional
        A cache of the plant models by measured signals and sample time; pass the same
        dict across calls at one pose to linearise once.

    Returns
    -------
    dict
        ``stable`` (bool) and ``least_damped`` (``frequency_hz`` in Hz, ``damping``), as in
        :meth:`flexctl.LoopAnalysis.summary`.
    """
    inner, delay = controller, 0
    while isinstance(inner, Delayed):
        delay += inner.delay
        inner = inner.controller
    delay += int(getattr(inner, "delay", 0) or 0)
    law = linear_law(arm, inner, pose)  # a schedule frozen at the pose, as analyze does
    dt = law.dt
    key = (law.measured, dt, law.read_previous_torque)
    plants = {} if plants is None else plants
    if key not in plants:  # depends on the arm and the pose only: linearised once
        plants[key] = plant_model(arm, pose, law, dt)
    P = plants[key]
    K = law.closed(delay)
    tag = 0 if dt is None else dt
    A = np.asarray(close_loop(ct.ss(P.A, P.B, P.C, P.D, dt=tag),
                              ct.ss(K.A, K.B, K.C, K.D, dt=tag)).A, dtype=float)
    lam = np.linalg.eigvals(A)
    _, zeta = pole_damping(lam, dt)
    stable = bool(np.all(zeta > undamped_tolerance(lam, A, dt)))
    # the least damped mode, one of each complex pair, pure delays left out (as analyze)
    keep = lam.imag >= -1e-12 * np.maximum(np.abs(lam), 1.0)
    if dt is not None:
        keep &= np.abs(lam) >= 1e-6
    wn, z = pole_damping(lam[keep], dt)
    k = int(np.argmin(z))
    f = wn[k] / (2 * np.pi) if np.isfinite(wn[k]) else float("nan")
    return {"stable": stable,
            "least_damped": {"frequency_hz": float(f"{f:.6g}"), "damping": float(f"{z[k]:.6g}")}}


class TuningPanel:
    """The tuning panel of :func:`tune`; display it in a notebook cell.

    Attributes
    ----------
    sliders : dict of str to ipywidgets widget
        ``pd_hz``, ``pd_zeta``, ``tip_error``, ``joint_angle``, ``joint_rate``,
        ``torque``, ``noise_ratio``, ``shaper`` (those that apply to ``designs``).
    controllers : dict of str to Controller
        The current designs, by name (``"PD"``, ``"LQR"``, ``"LQG"``, ``"ROBUST"``).
    comparison : Comparison
        Their last simulations (a design a move did not change keeps its run).
    table : pandas.DataFrame
        Metrics of the last simulations, one row per design.
    checks : dict of str to dict
        :func:`loop_check` of each design: ``stable`` and ``least_damped``, on every move.
    verdicts : dict of str to dict
        ``flexctl.analyze(arm, controller, pose).summary()`` of the designs analysed on
        request (:meth:`analyze`, the ``analyze`` button); a move drops those it redesigns.
    latency : Latency
        Wall time in s of the last :meth:`update`, by part (``latency.total``; ``float``
        of it is the total).
    figure : matplotlib.figure.Figure
        Joint angles, tip deflection and torques; a move updates its lines in place.
    live_canvas : bool
        True when the figure is on ipympl's canvas widget (ipympl installed): it redraws in
        the notebook after a move; otherwise the panel shows it as a PNG after each move.
    widget : ipywidgets.VBox
        The whole panel.
    """

    def __init__(self, arm: FlexibleArm, maneuver: Maneuver, designs: Sequence[str],
                 t_final: float, dt_out: float, pose: tuple[float, float],
                 sample_time: float, save_dir: Path) -> None:
        w = _widgets()

        self.arm, self.maneuver, self.designs = arm, maneuver, tuple(designs)
        self.t_final, self.dt_out, self.pose = t_final, dt_out, pose
        self.sample_time, self.save_dir = sample_time, save_dir
        self._sensors = Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14, seed=1)
        # what does not change with a slider: the linearisation at the pose (the LQR's and
        # LQG's design model), the plant models of the stability check, the shapers
        self._lin = linearize(arm, *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
        if "lqg" in self.designs:  # the LQG's: the arm with the certified LQG's damping
            self._lin_lqg = linearize(damped_design_arm(arm, CERTIFIED_LQG["design_damping"]),
                                      *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
        self._plants: dict = {}
        self._shapers: dict[str, Any] = {}
        # per design: (key of the sliders it reads, controller) and (key, shaper, its run)
        self._designed: dict[str, tuple[Any, Controller]] = {}
        self._runs: dict[str, tuple[Any, Comparison]] = {}
        self.certificates: dict[str, Certificate] = {}
        self.verdicts: dict[str, dict[str, Any]] = {}
        self._peaks: dict[str, str] = {}  # analyze's words for the input sensitivity peak
        self._lqg_gain: tuple[Any, Any] = (None, None)  # (weights, the sampled LQR's K)
        style = {"description_width": "11em"}
        layout = w.Layout(width="26em")

        def log_slider(desc, value, lo, hi):
            # the exponent grid (steps of 0.1 from lo) shifted to pass through the start
            # value, so that a move back returns to it exactly
            shift = np.log10(value) - lo
            shift -= 0.1 * round(shift / 0.1)
            return w.FloatLogSlider(value=value, base=10, min=lo + shift, max=hi + shift,
                                    step=0.1, description=desc, style=style, layout=layout,
                                    continuous_update=False, readout_format=".3g")

        s: dict[str, Any] = {}
        if "pd" in self.designs:
            s["pd_hz"] = w.FloatSlider(value=2.0, min=0.5, max=5.0, step=0.1,
                                       description="PD bandwidth (Hz)", style=style,
                                       layout=layout, continuous_update=False)
            s["pd_zeta"] = w.FloatSlider(value=0.7, min=0.3, max=1.5, step=0.05,
                                         description="PD damping ratio", style=style,
                                         layout=layout, continuous_update=False)
        if "lqr" in self.designs:
            s["tip_error"] = log_slider("LQR tip error (m)", 0.01, -3, -1)
        if "lqr" in self.designs or "lqg" in self.designs:  # the LQG reads these two too
            s["joint_angle"] = log_slider("LQR joint angle (rad)", 0.1, -2, 0)
            s["joint_rate"] = log_slider("LQR joint rate (rad/s)", 1.0, -1, 1)
        if "lqr" in self.designs:
            s["torque"] = log_slider("LQR torque (N m)", 0.05, -2, 0)
        if "lqg" in self.designs:  # its own regulator: the certified LQG's by default
            s["lqg_tip_error"] = log_slider("LQG tip error (m)", CERTIFIED_LQG["tip_error"],
                                            -3, -1)
            s["lqg_torque"] = log_slider("LQG torque (N m)", CERTIFIED_LQG["torque"], -2, 0)
            s["noise_ratio"] = log_slider("Kalman Qn / Rn (1/s^3)", CERTIFIED_LQG["Qn"] / (
                self._sensors.noise_std ** 2), 2, 8)
        s["shaper"] = w.Dropdown(options=SHAPERS, value="none", description="input shaper",
                                 style=style, layout=layout)
        self.sliders = s
        for widget in s.values():
            widget.observe(lambda change: self.update(), names="value")

        self._build_figure()
        self._plot_out = w.Output()
        self._table = w.HTML()
        self._verdict = w.HTML()
        self._timing = w.HTML()
        names = [n.upper() for n in self.designs]
        self._which = w.Dropdown(options=names, value=names[0], description="save",
                                 layout=w.Layout(width="14em"))
        self._file = w.Text(value="gains.json", layout=w.Layout(width="16em"))
        self._save = w.Button(description="save gains", icon="save")
        self._status = w.HTML()
        self._save.on_click(lambda _: self._on_save())
        # the full loop analysis sweeps frequencies (0.05 to 0.3 s a design): on request
        self._analyze = w.Button(description="analyze", icon="search",
                                 tooltip="sensitivity peak and disk margin of every design")
        self._analyze.on_click(lambda _: self._on_analyze())
        # a certificate takes seconds to a minute: on request, not on every slider move
        self._certify = w.Button(description="certify", icon="check")
        self._certify.on_click(lambda _: self._on_certify())
        self._cert = w.HTML()
        self._cert_shown: str | None = None  # the design whose certificate _cert shows
        controls = w.VBox(list(s.values()))
        saving = w.VBox([w.HBox([self._which, self._file, self._save, self._certify,
                                 self._status]), self._cert])
        shown = self.figure.canvas if self.live_canvas else self._plot_out
        self.widget = w.VBox([controls, w.HBox([self._analyze, self._verdict]), self._timing,
                              shown, self._table, saving])
        self.update()

    # ------------------------------------------------------------ the work
    def _weights(self) -> LQRWeights:
        s = self.sliders
        return LQRWeights(tip_error=s["tip_error"].value, joint_angle=s["joint_angle"].value,
                          joint_rate=s["joint_rate"].value, torque=s["torque"].value)

    def _lqg_weights(self) -> LQRWeights:
        """The LQG's regulator: its own tip error and torque, the LQR's joint sliders."""
        s = self.sliders
        return LQRWeights(tip_error=s["lqg_tip_error"].value,
                          joint_angle=s["joint_angle"].value,
                          joint_rate=s["joint_rate"].value, torque=s["lqg_torque"].value)

    def _keys(self) -> dict[str, tuple]:
        """Per design, the slider values it depends on."""
        s, keys = self.sliders, {}
        if "pd" in self.designs:
            keys["PD"] = (s["pd_hz"].value, s["pd_zeta"].value)
        if "lqr" in self.designs:
            keys["LQR"] = tuple(dataclasses.astuple(self._weights()))
        if "lqg" in self.designs:
            keys["LQG"] = tuple(dataclasses.astuple(self._lqg_weights())) + (
                s["noise_ratio"].value,)
        if "robust" in self.designs:
            keys["ROBUST"] = ()  # designed once: no slider moves it
        return keys

    def _design_one(self, name: str) -> Controller:
        s = self.sliders
        if name == "PD":
            return PD.from_rigid_spec(self.arm, 2 * np.pi * s["pd_hz"].value,
                                      s["pd_zeta"].value, pose=tuple(self.maneuver.start))
        if name == "LQR":
            # no feedforward: a static state feedback, so it runs on the compiled path
            return design_lqr(self._lin, self._weights()).controller()
        if name == "ROBUST":  # the demo's certified law, synthesised for this arm
            return robust_design(self.arm, sample_time=self.sample_time)
        Ts = self.sample_time
        weights = dataclasses.astuple(self._lqg_weights())
        if self._lqg_gain[0] != weights:  # the noise ratio moves the estimator only
            self._lqg_gain = (weights, design_lqr(self._lin_lqg, self._lqg_weights(),
                                                  sample_time=Ts))
        Rn = self._sensors.noise_std ** 2
        return design_lqg(self._lin_lqg, self._lqg_gain[1], sensors=self._sensors,
                          sample_time=Ts, Qn=s["noise_ratio"].value * Rn,
                          feedforward=CERTIFIED_LQG["feedforward"])

    def _design(self) -> dict[str, Controller]:
        """The designs for the sliders; those whose sliders did not move are kept (and their
        verdicts and certificates with them)."""
        out = {}
        for name, key in self._keys().items():
            old = self._designed.get(name)
            if old is None or old[0] != key:
                self._designed[name] = (key, self._design_one(name))
                self.certificates.pop(name, None)
                self.verdicts.pop(name, None)
            out[name] = self._designed[name][1]
        return out

    def _maneuver(self) -> Maneuver:
        kind = self.sliders["shaper"].value
        if kind == "none":
            return self.maneuver
        if kind not in self._shapers:  # depends on the arm and the pose only
            self._shapers[kind] = design_shaper(self.arm, self.pose, kind=kind)
        return self._shapers[kind].shape(self.maneuver)

    def update(self) -> None:
        """Redesign what the sliders changed, re-simulate it, check every loop, redraw.

        A design whose sliders did not move keeps its controller and its run unless the
        shaper changed; the stability check (:func:`loop_check`) runs on every design; the
        full :func:`flexctl.analyze` verdict and the certificate of a redesigned design are
        dropped until asked again. :attr:`latency` gets the time of each part.
        """
        t0 = time.perf_counter()
        keys = self._keys()
        shaper = self.sliders["shaper"].value
        stale = [name for name, key in keys.items()
                 if self._runs.get(name, (None,))[0] != (key, shaper)]
        self.controllers = self._design()
        maneuver = self._maneuver()
        t1 = time.perf_counter()
        if self._cert_shown not in self.certificates:  # the design it was for changed
            self._cert.value = ""
        # a shaper delays the end of the maneuver: keep the residual window after it
        t_final = max(self.t_final, float(maneuver.t_end) + RESIDUAL_WINDOW)

        def run(name):
            return compare(self.arm, {name: self.controllers[name]}, maneuver, t_final,
                           self.dt_out)

        # the compiled kernels release the GIL: several stale designs run side by side
        workers = min(len(stale), os.cpu_count() or 1)
        if workers > 1:
            with ThreadPoolExecutor(workers) as pool:
                runs = list(pool.map(run, stale))
        else:
            runs = [run(name) for name in stale]
        for name, cmp in zip(stale, runs):
            self._runs[name] = ((keys[name], shaper), cmp)
        self.comparison = _merge([self._runs[name][1] for name in self.controllers])
        self.table = self.comparison.table
        t2 = time.perf_counter()
        self.checks = {name: loop_check(self.arm, c, self.pose, self._plants)
                       for name, c in self.controllers.items()}
        t3 = time.perf_counter()
        self._draw()
        self._show_text()
        self.figure.canvas.draw_idle()
        t4 = time.perf_counter()
        shown = self._render()
        t5 = time.perf_counter()
        self.latency = Latency(design=t1 - t0, simulate=t2 - t1, analyze=t3 - t2, draw=t4 - t3,
                               render=t5 - t4 if shown else 0.0, total=t5 - t0,
                               changed=tuple(stale))
        self._timing.value = f"<i>{self.latency}</i>"

    def analyze(self, design: str | None = None) -> dict[str, dict[str, Any]]:
        """The full :func:`flexctl.analyze` verdict of ``design`` (default: every design).

        The sensitivity peak at the plant input and the disk margin take frequency sweeps
        (0.05 to 0.3 s a design at 4 + 4 elements), so a slider move shows only the stability
        check; this fills :attr:`verdicts` and the panel's verdict line until the next move
        that redesigns the design. A saved gains file carries the same verdict.

        Parameters
        ----------
        design : str, optional
            ``"PD"``, ``"LQR"``, ``"LQG"`` or ``"ROBUST"``; every current design by default.

        Returns
        -------
        dict of str to dict
            :attr:`verdicts`.
        """
        names = list(self.controllers) if design is None else [design.upper()]
        for name in names:
            if name not in self.controllers:
                raise ParameterError(f"design must be one of {list(self.controllers)}; got "
                                     f"{design!r}")
            an = analyze(self.arm, self.controllers[name], self.pose)
            self.verdicts[name] = an.summary()
            self._peaks[name] = an.peak_text("input") if an.stable else ""
        self._show_text()
        return self.verdicts

    def _on_analyze(self) -> None:
        try:
            self.analyze()
        except Exception as exc:  # shown in the panel, not raised into the event loop
            self._verdict.value = f"<span style='color:#b00'>not analysed: {exc}</span>"

    def _build_figure(self) -> None:
        """The axes and one line per design and signal, made once; moves update their data."""
        self.figure, self.live_canvas = _new_figure((8.5, 8.5))
        axes = self.figure.subplots(4, 1, sharex=True)
        # a fixed layout: constrained layout would cost as much again on every redraw
        self.figure.subplots_adjust(left=0.1, right=0.8, bottom=0.06, top=0.95, hspace=0.12)
        self._axes = axes
        self._lines: dict[str, dict[str, Any]] = {}
        markers = ("", "o", "s", "^")
        for k, name in enumerate(n.upper() for n in self.designs):
            style = dict(color=f"C{k}", lw=max(0.8, 2.6 - 0.8 * k))
            if k:  # a marker of its own, staggered, as Comparison.figure: coinciding lines show
                style.update(marker=markers[k % len(markers)], ms=5, mfc="white", mec=f"C{k}",
                             mew=1.2)  # ten per run, staggered (_draw sets where)
            (phi,) = axes[0].plot([], [], label=f"{name}: phi", **style)
            (beta,) = axes[0].plot([], [], ls="--", label=f"{name}: beta", **style)
            (tip,) = axes[1].plot([], [], label=name, **style)
            (tau1,) = axes[2].plot([], [], label=name, **style)
            (tau2,) = axes[3].plot([], [], label=name, **style)
            self._lines[name] = dict(phi=phi, beta=beta, tip=tip, tau1=tau1, tau2=tau2)
        (self._ref_phi,) = axes[0].plot([], [], "k:", lw=1, label="phi reference")
        (self._ref_beta,) = axes[0].plot([], [], color="k", ls=(0, (6, 2, 1, 2)), lw=1,
                                         label="beta reference")
        self._ends = []
        for ax, ylabel in zip(axes, ("joint angle (rad)", "tip deflection (mm)",
                                     "tau1, joint 1 (N m)", "tau2, joint 2 (N m)")):
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            self._ends.append(ax.axvline(0.0, color="0.6", lw=0.8))
            ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        axes[-1].set_xlabel("time (s)")

    def _draw(self) -> None:
        """New data into the existing lines, limits rescaled, the title rewritten."""
        results = self.comparison.results
        for name, r in results.items():
            lines = self._lines[name]
            lines["phi"].set_data(r.t, r.phi)
            lines["beta"].set_data(r.t, r.beta)
            lines["tip"].set_data(r.t, 1e3 * r.tip_deflection)
            lines["tau1"].set_data(r.t, r.tau[:, 0])
            lines["tau2"].set_data(r.t, r.tau[:, 1])
            k, every = list(self._lines).index(name), max(1, r.t.size // 10)
            for line in lines.values():
                line.set_markevery((k * every // len(self._lines), every))
        r = next(iter(results.values()))
        self._ref_phi.set_data(r.t, r.theta_ref[:, 0])
        self._ref_beta.set_data(r.t, r.theta_ref[:, 1])
        t_end = float(self.comparison.maneuver.t_end)
        for line in self._ends:
            line.set_xdata([t_end, t_end])
        for ax in self._axes:  # y from the data; x, shared, once: the simulated time
            ax.relim()
            ax.autoscale_view(scalex=False)
        self._axes[0].set_xlim(float(r.t[0]), float(r.t[-1]))
        self._axes[0].set_title(f"{', '.join(results)} on "
                                f"{maneuver_text(self.comparison.maneuver)}", fontsize="medium")

    def _render(self) -> bool:
        """Show the figure in the notebook (rasterised to PNG there); False headless and on
        ipympl's canvas (it draws on ``draw_idle``, after the move)."""
        from IPython import get_ipython
        from IPython.display import clear_output, display

        if self.live_canvas or getattr(get_ipython(), "kernel", None) is None:
            return False
        with self._plot_out:
            clear_output(wait=True)
            display(self.figure)
        return True

    def _show_text(self) -> None:
        shown = self.table[["settling_time_s", "phi_overshoot_pct", "peak_tip_deflection_m",
                            "residual_tip_rms_m", "peak_tau1_Nm", "peak_tau2_Nm"]]
        self._table.value = shown.to_html(float_format=lambda v: f"{v:.4g}")
        rows = []
        for name, c in self.checks.items():
            word = "stable" if c["stable"] else "<b>NOT stable</b>"
            ld = c["least_damped"]
            row = (f"{name}: {word}, least damped mode {ld['frequency_hz']:.1f} Hz "
                   f"(damping ratio {ld['damping']:.3g}), ")
            v = self.verdicts.get(name)
            if v is None:
                row += ("sensitivity peak and disk margin: not computed on slider moves, "
                        "press analyze")
            elif not v["stable"] or v["sensitivity_peak"]["value"] is None:
                # a peak bounds nothing for an unstable loop (and is null for an undamped one)
                row += "sensitivity peaks and margins do not apply"
            else:
                dm = v["disk_margin"]
                row += (f"input sensitivity peak {self._peaks[name]}, input disk margin "
                        + ("n/a" if dm is None else f"{dm:.3g}"))
            rows.append(row)
        self._verdict.value = "<br>".join(rows)

    def save(self, path: str | Path, design: str | None = None) -> Path:
        """Save the current ``design`` (``"PD"``, ``"LQR"``, ``"LQG"``, ``"ROBUST"``; default
        the first) as a gains file, with the arm; returns its path."""
        name = (design or next(iter(self.controllers))).upper()
        if name not in self.controllers:
            raise ParameterError(f"design must be one of {list(self.controllers)}; got {design!r}")
        ctrl = self.controllers[name]
        path = Path(path)
        if not path.is_absolute():
            path = self.save_dir / path
        extra: dict[str, Any] = {}
        if name != "PD":
            extra["weights"] = self._weights()
            extra["operating_point"] = self._lin.operating_point
        save_gains(path, ctrl, arm=self.arm, certificate=self.certificates.get(name), **extra)
        return path

    def certify(self, design: str | None = None) -> Certificate:
        """Certify the current ``design`` over the corners of the default uncertainty set.

        :func:`flexctl.certify` against a disk margin of 0.3 over the corners of
        :data:`~flexctl.DEFAULT_UNCERTAINTY` (payload, damping, EI, delay of a sampled law,
        five poses: 80 points, 40 for a continuous law); the
        certificate is shown under the buttons, kept until a slider move changes the design
        (the shaper does not) and saved with the design's gains. ``flexctl certify GAINS``
        checks the full grid.

        Parameters
        ----------
        design : str, optional
            ``"PD"``, ``"LQR"``, ``"LQG"`` or ``"ROBUST"``; the one chosen in the panel by
            default.
        """
        name = (design or self._which.value).upper()
        if name not in self.controllers:
            raise ParameterError(f"design must be one of {list(self.controllers)}; got {design!r}")
        uncertainty = DEFAULT_UNCERTAINTY
        if self.controllers[name].sample_time is None:  # delays are samples of a sampled law
            uncertainty = Uncertainty.from_dict({**uncertainty.to_dict(),
                                                 "delay_samples": [0, 0]})
        cert = certify(self.arm, self.controllers[name], uncertainty,
                       Requirements(disk_margin=0.3), n_per_range=2, refine=False)
        self.certificates[name] = cert
        color = "#070" if cert.verdict == "robust" else "#b00"
        self._cert.value = f"<span style='color:{color}'>{name}: {cert}</span>"
        self._cert_shown = name
        return cert

    def _on_certify(self) -> None:
        try:
            self.certify()
        except Exception as exc:  # shown in the panel, not raised into the event loop
            self._cert.value = f"<span style='color:#b00'>not certified: {exc}</span>"
            self._cert_shown = None

    def _on_save(self) -> None:
        try:
            path = self.save(self._file.value, self._which.value)
        except Exception as exc:  # shown in the panel, not raised into the event loop
            self._status.value = f"<span style='color:#b00'>not saved: {exc}</span>"
        else:
            self._status.value = f"saved {path}"

    def _repr_mimebundle_(self, **kwargs: Any):
        return self.widget._repr_mimebundle_(**kwargs)


def tune(
    arm: FlexibleArm,
    maneuver: Maneuver,
    designs: Sequence[str] = ("pd", "lqr"),
    *,
    t_final: float | None = None,
    dt_out: float = 2e-3,
    pose: tuple[float, float] | None = None,
    sample_time: float = 2e-3,
    save_dir: str | Path = ".",
) -> TuningPanel:
    """An interactive tuning panel for ``designs`` on ``maneuver`` (display it in a cell).

    Parameters
    ----------
    arm : FlexibleArm
        The nonlinear plant; small meshes (4 + 4) keep the panel live.
    maneuver : Maneuver
        The reference every design runs.
    designs : sequence of {"pd", "lqr", "lqg", "robust"}
        Which designs to tune side by side. A move re-simulates only the designs it
        changes; the LQG (sampled at ``sample_time``, its run restarted every sample) costs
        some three times a PD's or LQR's run (``benchmarks/run.py --only panel``).
        ``"robust"`` adds the certified output-feedback law of the demo
        (:func:`flexctl.demo.robust_design`: H-infinity from phi and gamma, sampled at
        ``sample_time``), synthesised once for ``arm`` (about 2 s; no slider moves it, the
        shaper re-runs it), to compare the tuned ones with. Needs slycot (``pip install
        'flexctl[robust]'``). The LQG's sliders start at :data:`flexctl.design.robust.
        CERTIFIED_LQG` (designed on the arm with at least 1e-4 s of structural damping,
        plus the rigid arm's computed torque): certified over the default uncertainty set
        on the Table I arm at 2 ms; a move away from them may not be, and the ``certify``
        button says whether it is.
    t_final : float, optional
        Simulated time in s; by default the maneuver's end plus the metrics' residual
        window (1 s), extended when a shaper delays the end.
    dt_out : float
        Output spacing in s.
    pose : (float, float), optional
        Design pose (LQR, LQG, shaper, stability check and verdict) in rad; by default
        the maneuver's end.
    sample_time : float
        Sample time of the LQG in s.
    save_dir : path
        Folder of the gains files the save button writes (relative names).

    Returns
    -------
    TuningPanel

    Raises
    ------
    ImportError
        If ipywidgets is not installed.
    """
    _widgets()
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    designs = tuple(d.lower() for d in ([designs] if isinstance(designs, str) else designs))
    bad = [d for d in designs if d not in DESIGNS]
    if bad or not designs:
        raise ParameterError(f"designs must be a non-empty subset of {DESIGNS}; got {designs}")
    t_final = (float(maneuver.t_end) + RESIDUAL_WINDOW if t_final is None
               else float(t_final))
    pose = tuple(map(float, maneuver.end)) if pose is None else tuple(map(float, pose))
    return TuningPanel(arm, maneuver, designs, t_final, dt_out, pose, sample_time,
                       Path(save_dir))
