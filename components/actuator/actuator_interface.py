"""Actuator FMU interface, declared once: read by the wrapper, build_fmus.py and the tests.

No imports from the model on purpose: this file is bundled at the top level of the FMU and
also imported as ``components.actuator.actuator_interface``; tests check that the defaults
here equal ``ActuatorParams()`` and ``paper_schedule()`` and that ``FaultKind`` equals
``actuator_model.KINDS``.
"""

MODEL_NAME = "Actuator"
DESCRIPTION = ("Actuator with smooth saturation and asymmetric dead zone, "
               "tau_sd = u_M tanh(iota(v)/u_M), and scheduled faults tau = tau_sd + phi "
               "(Zhang et al. 2022, eq. 9, 11, 12, 52)")
DEFAULT_EXPERIMENT = dict(start=0.0, stop=20.0, step=1e-3)
#: Enumeration items in value order 1..4 (must equal actuator_model.KINDS).
ENUMERATIONS: dict[str, tuple[str, ...]] = {"FaultKind": ("abrupt", "incipient", "stuck",
                                                          "float")}
CAN_GET_AND_SET_STATE = True

JOINTS = (1, 2)
N_WINDOWS = 4
#: Every joint-indexed actuator parameter (per joint i: "u_M[i]", ...), Section 4.2.
ACTUATOR_PARAMS = ("u_M", "k", "r", "zeta_l", "zeta_r")
#: Per-window scalar fields and per-window, per-joint fields of the fault schedule.
WINDOW_FIELDS = ("start", "stop", "enabled", "kind", "ramp")
WINDOW_JOINT_FIELDS = ("D", "offset", "amplitude", "omega", "phase")

INPUTS = ("v[1]", "v[2]")
TAU_SD = ("tau_sd[1]", "tau_sd[2]")
TAU = ("tau[1]", "tau[2]")
PHI = ("phi[1]", "phi[2]")
FAULT_ACTIVE = "fault_active"
#: Outputs in the order the wrapper stores them.
OUTPUTS = (*TAU_SD, *TAU, *PHI, FAULT_ACTIVE)

_S42 = "Section 4.2"
_DEFAULTS = {"u_M": (13.0, 10.0), "k": (1.0, 1.0), "r": (2.0, 3.0), "zeta_l": (2.0, 1.0),
             "zeta_r": (10.0, 3.0)}
_UNITS = {"u_M": "N.m", "k": "", "r": "1/N.m", "zeta_l": "N.m", "zeta_r": "N.m"}
_TEXT = {"u_M": "Saturation bound of tau_sd (eq. 11)",
         "k": "Slope of the dead zone outside its band (eq. 12)",
         "r": "Smoothness of the dead-zone corners (eq. 12)",
         "zeta_l": "Left dead-zone point: the band is [-zeta_l, zeta_r] (eq. 12)",
         "zeta_r": "Right dead-zone point: the band is [-zeta_l, zeta_r] (eq. 12)"}

# Eq. 52: phi = -0.4 tau_sd on [5, 10); -0.4 tau_sd + (2 cos t, 2) on [13, 18).
_WINDOW_DEFAULTS = {
    1: dict(start=5.0, stop=10.0, enabled=True, D=(0.4, 0.4)),
    2: dict(start=13.0, stop=18.0, enabled=True, D=(0.4, 0.4), offset=(0.0, 2.0),
            amplitude=(2.0, 0.0), omega=(1.0, 0.0)),
}
_WINDOW_UNITS = {"start": "s", "stop": "s", "ramp": "s", "D": "", "offset": "N.m",
                 "amplitude": "N.m", "omega": "rad/s", "phase": "rad"}


def _param(name: str, start: float, unit: str, description: str) -> dict:
    row = dict(name=name, causality="parameter", variability="fixed", type="Real",
               start=start, description=description)
    if unit:
        row["unit"] = unit
    return row


def _out(name: str, deps: tuple[str, ...], description: str) -> dict:
    return dict(name=name, causality="output", variability="continuous", type="Real",
                unit="N.m", description=description, depends_on=deps)


def _window_rows(n: int) -> list[dict]:
    d = _WINDOW_DEFAULTS.get(n, {})
    w = f"fault[{n}]"
    source = "eq. 52" if n in _WINDOW_DEFAULTS else "unused by default"
    rows = [
        _param(f"{w}.start", d.get("start", 0.0), "s",
               f"Window {n} opens at this time (inclusive; {source})"),
        _param(f"{w}.stop", d.get("stop", 0.0), "s",
               f"Window {n} closes at this time (exclusive; {source})"),
        dict(name=f"{w}.enabled", causality="parameter", variability="fixed", type="Boolean",
             start=d.get("enabled", False), description=f"Window {n} takes part in the schedule"),
        dict(name=f"{w}.kind", causality="parameter", variability="fixed", type="Enumeration",
             declared_type="FaultKind", start=1,
             description=f"Window {n} fault kind: abrupt (eq. 9), incipient (D and bias ramp "
             "in), stuck (tau held at its value when the window opens), float (tau = 0)"),
        _param(f"{w}.ramp", 1.0, "s", f"Window {n}: ramp-in time of an incipient fault"),
    ]
    for field in WINDOW_JOINT_FIELDS:
        for j in JOINTS:
            value = d.get(field, (0.0, 0.0))[j - 1]
            text = {"D": f"loss of effectiveness D_{j} in [0, 1] (eq. 9)",
                    "offset": f"constant bias on joint {j} (eq. 52)",
                    "amplitude": f"amplitude of the cosine bias on joint {j} (eq. 52)",
                    "omega": f"angular frequency of the cosine bias on joint {j}",
                    "phase": f"phase of the cosine bias on joint {j}"}[field]
            rows.append(_param(f"{w}.{field}[{j}]", value, _WINDOW_UNITS[field],
                               f"Window {n}: {text}"))
    return rows


VARIABLES = (
    *(dict(name=f"v[{j}]", causality="input", variability="continuous", type="Real",
           unit="N.m", start=0.0, description=f"Actuator command v_{j} (eq. 11-13)")
      for j in JOINTS),
    *(_out(f"tau_sd[{j}]", (f"v[{j}]",),
           f"Healthy actuator torque u_M tanh(iota(v)/u_M) of joint {j} (eq. 11)")
      for j in JOINTS),
    *(_out(f"tau[{j}]", (f"v[{j}]",), f"Delivered torque tau_sd + phi of joint {j} (eq. 8)")
      for j in JOINTS),
    *(_out(f"phi[{j}]", (f"v[{j}]",), f"Fault torque of joint {j} (eq. 9, 52)")
      for j in JOINTS),
    dict(name=FAULT_ACTIVE, causality="output", variability="discrete", type="Integer",
         description="1-based index of the active fault window, 0 when none (time only)",
         depends_on=()),
    *(_param(f"{p}[{j}]", _DEFAULTS[p][j - 1], _UNITS[p], f"{_TEXT[p]}, joint {j} ({_S42})")
      for p in ACTUATOR_PARAMS for j in JOINTS),
    *(row for n in range(1, N_WINDOWS + 1) for row in _window_rows(n)),
)

#: Declared ranges (FMI ``min``/``max``, name -> (min, max), None = open), so that an
#: importer can refuse a value before instantiation; the build writes them into the model
#: descriptions. The model's check states the exact rule: ``min = 0`` stands for "> 0"
#: where zero is refused too.
RANGES = {
    **{f"{p}[{j}]": (0.0, None) for p in ACTUATOR_PARAMS for j in JOINTS},
    **{f"fault[{n}].D[{j}]": (0.0, 1.0) for n in range(1, N_WINDOWS + 1) for j in JOINTS},
    **{f"fault[{n}].kind": (1, len(ENUMERATIONS["FaultKind"])) for n in range(1, N_WINDOWS + 1)},
    **{f"fault[{n}].ramp": (0.0, None) for n in range(1, N_WINDOWS + 1)},
}


def param_names(name: str) -> tuple[str, ...]:
    """FMI names of one joint-indexed actuator parameter, e.g. ("u_M[1]", "u_M[2]")."""
    return tuple(f"{name}[{j}]" for j in JOINTS)


def window_name(n: int, field: str, joint: int | None = None) -> str:
    """FMI name of a fault-schedule parameter, e.g. window_name(2, "D", 1) = "fault[2].D[1]"."""
    return f"fault[{n}].{field}" + ("" if joint is None else f"[{joint}]")
