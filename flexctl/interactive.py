"""Interactive tuning in Jupyter: sliders for PD, LQR, estimator and shaper, live responses.

:func:`tune` builds a :class:`TuningPanel`: sliders for the PD's rigid
bandwidth and damping, the LQR's Bryson weights (tip error, joint angle, joint
rate, torque), the LQG estimator's noise ratio and the input shaper, and below
them the time responses on the nonlinear plant, the metrics table and a
verdict of :func:`flexctl.analyze` on the linear closed loop (stability, the
least damped mode, the sensitivity peak at the plant input). Every slider move redesigns and
re-simulates; a button saves the chosen design as a gains file.

Needs ipywidgets (``pip install 'flexctl[jupyter]'``); without it :func:`tune`
raises :class:`ImportError` saying so. The panel's logic (:meth:`TuningPanel.update`,
:meth:`TuningPanel.save`) runs headless, so it is tested without a browser.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .design.analysis import analyze
from .design.certify import (
    DEFAULT_UNCERTAINTY,
    Certificate,
    Requirements,
    Uncertainty,
    certify,
)
from .design.lqg import design_lqg
from .design.lqr import DESIGN_OUTPUTS, LQRWeights, design_lqr
from .design.sensors import Sensors
from .design.shaping import design_shaper
from .errors import ParameterError
from .io.gains import save_gains
from .model.arm import FlexibleArm
from .model.linearization import linearize
from .sim.comparison import RESIDUAL_WINDOW, compare
from .sim.controllers import PD, Controller
from .sim.maneuver import Maneuver, maneuver_text

__all__ = ["tune", "TuningPanel", "DESIGNS", "SHAPERS"]

#: Design kinds the panel can tune.
DESIGNS = ("pd", "lqr", "lqg")
#: Shaper choices (``"none"``: the maneuver as given).
SHAPERS = ("none", "zv", "zvd", "ei")


def _widgets():
    try:
        import ipywidgets
    except ImportError as exc:  # the panel is optional; say how to get it
        raise ImportError("flexctl.interactive.tune needs ipywidgets: "
                          "pip install 'flexctl[jupyter]'") from exc
    return ipywidgets


class TuningPanel:
    """The tuning panel of :func:`tune`; display it in a notebook cell.

    Attributes
    ----------
    sliders : dict of str to ipywidgets widget
        ``pd_hz``, ``pd_zeta``, ``tip_error``, ``joint_angle``, ``joint_rate``,
        ``torque``, ``noise_ratio``, ``shaper`` (those that apply to ``designs``).
    controllers : dict of str to Controller
        The current designs, by name (``"PD"``, ``"LQR"``, ``"LQG"``).
    comparison : Comparison
        Their last simulation.
    table : pandas.DataFrame
        Metrics of the last simulation, one row per design.
    verdicts : dict of str to dict
        ``flexctl.analyze(arm, controller, pose).summary()`` of each design.
    latency : float
        Wall time in s of the last :meth:`update` (design, simulation, drawing).
    figure : matplotlib.figure.Figure
        Joint angles, tip deflection and torques, redrawn on every update.
    widget : ipywidgets.VBox
        The whole panel.
    """

    def __init__(self, arm: FlexibleArm, maneuver: Maneuver, designs: Sequence[str],
                 t_final: float, dt_out: float, pose: tuple[float, float],
                 sample_time: float, save_dir: Path) -> None:
        w = _widgets()
        import matplotlib.pyplot as plt

        self.arm, self.maneuver, self.designs = arm, maneuver, tuple(designs)
        self.t_final, self.dt_out, self.pose = t_final, dt_out, pose
        self.sample_time, self.save_dir = sample_time, save_dir
        self._sensors = Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14, seed=1)
        self._lin = linearize(arm, *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
        style = {"description_width": "11em"}
        layout = w.Layout(width="26em")

        def log_slider(desc, value, lo, hi):
            return w.FloatLogSlider(value=value, base=10, min=lo, max=hi, step=0.1,
                                    description=desc, style=style, layout=layout,
                                    continuous_update=False, readout_format=".3g")

        s: dict[str, Any] = {}
        if "pd" in self.designs:
            s["pd_hz"] = w.FloatSlider(value=2.0, min=0.5, max=5.0, step=0.1,
                                       description="PD bandwidth (Hz)", style=style,
                                       layout=layout, continuous_update=False)
            s["pd_zeta"] = w.FloatSlider(value=0.7, min=0.3, max=1.5, step=0.05,
                                         description="PD damping ratio", style=style,
                                         layout=layout, continuous_update=False)
        if "lqr" in self.designs or "lqg" in self.designs:
            s["tip_error"] = log_slider("LQR tip error (m)", 0.01, -3, -1)
            s["joint_angle"] = log_slider("LQR joint angle (rad)", 0.1, -2, 0)
            s["joint_rate"] = log_slider("LQR joint rate (rad/s)", 1.0, -1, 1)
            s["torque"] = log_slider("LQR torque (N m)", 0.05, -2, 0)
        if "lqg" in self.designs:
            s["noise_ratio"] = log_slider("Kalman Qn / Rn (1/s^3)", 1e5, 2, 8)
        s["shaper"] = w.Dropdown(options=SHAPERS, value="none", description="input shaper",
                                 style=style, layout=layout)
        self.sliders = s
        for widget in s.values():
            widget.observe(lambda change: self.update(), names="value")

        self.figure, self._axes = plt.subplots(4, 1, sharex=True, figsize=(8.5, 8.5),
                                               layout="constrained")
        plt.close(self.figure)  # shown through the Output widget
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
        # a certificate takes seconds to a minute: on request, not on every slider move
        self._certify = w.Button(description="certify", icon="check")
        self._certify.on_click(lambda _: self._on_certify())
        self._cert = w.HTML()
        self.certificates: dict[str, Certificate] = {}
        controls = w.VBox(list(s.values()))
        saving = w.VBox([w.HBox([self._which, self._file, self._save, self._certify,
                                 self._status]), self._cert])
        self.widget = w.VBox([controls, self._verdict, self._timing, self._plot_out, self._table,
                              saving])
        self.update()

    # ------------------------------------------------------------ the work
    def _weights(self) -> LQRWeights:
        s = self.sliders
        return LQRWeights(tip_error=s["tip_error"].value, joint_angle=s["joint_angle"].value,
                          joint_rate=s["joint_rate"].value, torque=s["torque"].value)

    def _design(self) -> dict[str, Controller]:
        s, out = self.sliders, {}
        if "pd" in self.designs:
            out["PD"] = PD.from_rigid_spec(self.arm, 2 * np.pi * s["pd_hz"].value,
                                           s["pd_zeta"].value, pose=tuple(self.maneuver.start))
        if "lqr" in self.designs:
            # no feedforward: a static state feedback, so it runs on the compiled path
            out["LQR"] = design_lqr(self._lin, self._weights()).controller()
        if "lqg" in self.designs:
            Ts = self.sample_time
            K = design_lqr(self._lin, self._weights(), sample_time=Ts).K
            Rn = self._sensors.noise_std ** 2
            out["LQG"] = design_lqg(self._lin, K, sensors=self._sensors, sample_time=Ts,
                                    Qn=s["noise_ratio"].value * Rn)
        return out

    def _maneuver(self) -> Maneuver:
        kind = self.sliders["shaper"].value
        if kind == "none":
            return self.maneuver
        return design_shaper(self.arm, self.pose, kind=kind).shape(self.maneuver)

    def update(self) -> None:
        """Redesign from the sliders, re-simulate, redraw the responses, table and verdict."""
        t0 = time.perf_counter()
        self.controllers = self._design()
        self.certificates = {}  # of the designs the sliders just replaced
        if hasattr(self, "_cert"):
            self._cert.value = ""
        maneuver = self._maneuver()
        # a shaper delays the end of the maneuver: keep the residual window after it
        t_final = max(self.t_final, float(maneuver.t_end) + RESIDUAL_WINDOW)
        self.comparison = compare(self.arm, self.controllers, maneuver, t_final, self.dt_out)
        self.table = self.comparison.table
        self.verdicts = {name: analyze(self.arm, c, self.pose).summary()
                         for name, c in self.controllers.items()}
        self._draw()
        self._show()
        self.latency = time.perf_counter() - t0
        self._timing.value = f"<i>updated in {self.latency:.2f} s</i>"

    def _draw(self) -> None:
        axes = self._axes
        for ax in axes:
            ax.clear()
        for k, (name, r) in enumerate(self.comparison.results.items()):
            style = dict(color=f"C{k}", lw=max(0.8, 2.6 - 0.8 * k))
            axes[0].plot(r.t, r.phi, label=f"{name}: phi", **style)
            axes[0].plot(r.t, r.beta, ls="--", label=f"{name}: beta", **style)
            axes[1].plot(r.t, 1e3 * r.tip_deflection, label=name, **style)
            axes[2].plot(r.t, r.tau[:, 0], label=name, **style)
            axes[3].plot(r.t, r.tau[:, 1], label=name, **style)
        r = next(iter(self.comparison.results.values()))
        axes[0].plot(r.t, r.theta_ref[:, 0], "k:", lw=1, label="phi reference")
        axes[0].plot(r.t, r.theta_ref[:, 1], color="k", ls=(0, (6, 2, 1, 2)), lw=1,
                     label="beta reference")
        for ax, ylabel in zip(axes, ("joint angle (rad)", "tip deflection (mm)",
                                     "tau1, joint 1 (N m)", "tau2, joint 2 (N m)")):
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            ax.axvline(self.comparison.maneuver.t_end, color="0.6", lw=0.8)
            ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(f"{', '.join(self.comparison.results)} on "
                          f"{maneuver_text(self.comparison.maneuver)}", fontsize="medium")

    def _show(self) -> None:
        from IPython import get_ipython
        from IPython.display import clear_output, display

        if getattr(get_ipython(), "kernel", None) is not None:  # headless: no figure repr
            with self._plot_out:
                clear_output(wait=True)
                display(self.figure)
        shown = self.table[["settling_time_s", "phi_overshoot_pct", "peak_tip_deflection_m",
                            "residual_tip_rms_m", "peak_tau1_Nm", "peak_tau2_Nm"]]
        self._table.value = shown.to_html(float_format=lambda v: f"{v:.4g}")
        rows = []
        for name, v in self.verdicts.items():
            word = "stable" if v["stable"] else "<b>NOT stable</b>"
            ld, pk = v["least_damped"], v["sensitivity_peak"]
            # a peak bounds nothing for an unstable loop (and is null for an undamped one)
            peak = (f"input sensitivity peak {pk['value']:.3g} at {pk['frequency_hz']:.1f} Hz"
                    if v["stable"] and pk["value"] is not None else
                    "sensitivity peaks and margins do not apply")
            rows.append(f"{name}: {word}, least damped mode {ld['frequency_hz']:.1f} Hz "
                        f"(damping ratio {ld['damping']:.3g}), {peak}")
        self._verdict.value = "<br>".join(rows)

    def save(self, path: str | Path, design: str | None = None) -> Path:
        """Save the current ``design`` (``"PD"``, ``"LQR"``, ``"LQG"``; default the first) as
        a gains file, with the arm; returns its path."""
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
        certificate is shown under the buttons, kept until the next slider move and saved
        with the design's gains. ``flexctl certify GAINS`` checks the full grid.

        Parameters
        ----------
        design : str, optional
            ``"PD"``, ``"LQR"`` or ``"LQG"``; the one chosen in the panel by default.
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
        return cert

    def _on_certify(self) -> None:
        try:
            self.certify()
        except Exception as exc:  # shown in the panel, not raised into the event loop
            self._cert.value = f"<span style='color:#b00'>not certified: {exc}</span>"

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
    designs : sequence of {"pd", "lqr", "lqg"}
        Which designs to tune side by side. The LQG (sampled, simulated on the
        general path) takes several times longer per update than PD and LQR.
    t_final : float, optional
        Simulated time in s; by default the maneuver's end plus the metrics' residual
        window (1 s), extended when a shaper delays the end.
    dt_out : float
        Output spacing in s.
    pose : (float, float), optional
        Design pose (LQR, LQG, shaper, verdict) in rad; by default the maneuver's end.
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
