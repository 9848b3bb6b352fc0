"""The fault path of generated C: what ``NAME_step`` does with non-finite data.

A sample whose measurement ``y`` or reference ``ref`` holds a NaN or an infinity,
or whose command or new state is not finite, is a fault: ``NAME_step`` holds the
last good torque, resets the law's state as ``NAME_init`` does and raises
``s->fault[0]``; the torque it returns is always finite and within the limits.
:func:`step_function` writes that function around the law (``NAME_law``), and
:func:`fault_paragraph` the header's description of it.
"""

from __future__ import annotations

__all__ = ["FAULT_COUNT_MAX", "fault_paragraph", "finite_function", "step_function"]

#: Largest count ``fault[1]`` holds (exact in float too).
FAULT_COUNT_MAX = 16_777_216


def fault_paragraph(name: str) -> str:
    """The header's paragraph on faults, for the symbols of ``name``."""
    return ("Faults: if an entry of y or ref is not finite (NaN, inf), or the command or "
            "the new state is not finite (a huge measurement overflowed), NAME_step holds "
            "the last good torque (tau = tau_prev, the torque it returned at the last "
            "sample), resets the law's state as NAME_init does (the integrator, estimate "
            "and pending torque start again; tau_prev and the pending torque keep the held "
            "torque), and sets s->fault[0] = 1 and counts the sample in s->fault[1] (up "
            f"to {FAULT_COUNT_MAX}; NAME_fault(s) returns s->fault[0]). The next sample with "
            "finite data runs the law again and clears s->fault[0]. A finite measurement, "
            "however large (1e308), is data: the law runs on it and its torque is clipped, "
            "unless the command or the state it gives overflows. The check uses isfinite "
            "(math.h): do not compile with -ffast-math or -ffinite-math-only, which remove "
            "it.".replace("NAME", name))


def finite_function(name: str, R: str) -> str:
    """``NAME_finite(v, n)``: 1 if the n reals at v are all finite."""
    return (f"static int {name}_finite(const {R} *v, int n)\n{{\n    int i;\n"
            f"    for (i = 0; i < n; ++i)\n        if (!isfinite(v[i])) return 0;\n"
            f"    return 1;\n}}\n\n")


def step_function(name: str, R: str, checked: list[tuple[str, int]], limited: bool,
                  pending: list[str]) -> str:
    """``NAME_step``: the law if y, ref, the command and the new state are finite; else a fault.

    The fault holds the last good torque (``tau_prev``, finite and within the limits),
    resets the law's state as ``NAME_init`` does, with ``tau_prev`` (and the pending
    torques, the C lvalues ``pending`` of tau1's and tau2's) kept at the held torque, and
    raises ``fault``.
    """
    N = name.upper()
    cond = [f"{name}_finite(y, {N}_N_Y)", f"{name}_finite(ref, {N}_N_REF)",
            f"{name}_law(s, y, ref, tau)", f"{name}_finite(tau, 2)"]
    cond += [f"{name}_finite(s->{f}, {k})" for f, k in checked]
    joined = "\n            && ".join(cond)
    lines = [f"void {name}_step({name}_state *s, const {R} *y, const {R} *ref, {R} *tau)", "{",
             f"    {R} held[2], faults;", "    held[0] = s->tau_prev[0];",
             "    held[1] = s->tau_prev[1];", "    faults = s->fault[1];",
             f"    if ({joined}) {{", "        s->fault[0] = 0;", "        return;", "    }",
             "    /* fault: hold the last good torque, reset the law's state */",
             f"    {name}_init(s);"]
    if limited:  # the held torque is within the limits already; u0 of init might not be
        lines += [f"    if (held[0] > {N}_TAU1_LIMIT) held[0] = {N}_TAU1_LIMIT;",
                  f"    else if (held[0] < -{N}_TAU1_LIMIT) held[0] = -{N}_TAU1_LIMIT;",
                  f"    if (held[1] > {N}_TAU2_LIMIT) held[1] = {N}_TAU2_LIMIT;",
                  f"    else if (held[1] < -{N}_TAU2_LIMIT) held[1] = -{N}_TAU2_LIMIT;"]
    lines += ["    tau[0] = s->tau_prev[0] = held[0];", "    tau[1] = s->tau_prev[1] = held[1];"]
    lines += [f"    {lv} = held[{i}];" for i, lv in enumerate(pending)]
    lines += ["    s->fault[0] = 1;",
              f"    s->fault[1] = faults < {FAULT_COUNT_MAX}.0 ? faults + 1 : faults;", "}", ""]
    return "\n".join(lines) + "\n"
