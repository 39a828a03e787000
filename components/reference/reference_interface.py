"""Reference FMU interface, declared once: read by the wrapper, build_fmus.py and the tests."""
import math

MODEL_NAME = "Reference"
DESCRIPTION = ("Desired joint trajectory yd_i = offset_i + amp_i sin(omega_i t + phase_i) with "
               "analytic dyd, ddyd (Zhang et al. 2022, Section 4.1: yd = (sin t, cos t))")
DEFAULT_EXPERIMENT = dict(start=0.0, stop=20.0, step=1e-3)
ENUMERATIONS: dict[str, tuple[str, ...]] = {}
CAN_GET_AND_SET_STATE = True

JOINTS = (1, 2)
#: Parameter families in ReferenceParams field order.
PARAMS = ("amp", "omega", "phase", "offset")
YD = ("yd[1]", "yd[2]")
DYD = ("dyd[1]", "dyd[2]")
DDYD = ("ddyd[1]", "ddyd[2]")
OUTPUTS = (*YD, *DYD, *DDYD)

_S4 = "Section 4.1, yd = (sin t, cos t)"
_DEFAULTS = {"amp": (1.0, 1.0), "omega": (1.0, 1.0), "phase": (0.0, math.pi / 2),
             "offset": (0.0, 0.0)}
_UNITS = {"amp": "rad", "omega": "rad/s", "phase": "rad", "offset": "rad"}
_TEXT = {"amp": "Amplitude", "omega": "Angular frequency", "phase": "Phase at t = 0",
         "offset": "Constant offset"}
_OUT = {"yd": ("rad", "Desired angle"), "dyd": ("rad/s", "Desired angular velocity"),
        "ddyd": ("rad/s2", "Desired angular acceleration")}

VARIABLES = (
    *(dict(name=f"{o}[{j}]", causality="output", variability="continuous", type="Real",
           unit=_OUT[o][0], description=f"{_OUT[o][1]} of joint {j} at the communication time",
           depends_on=())
      for o in ("yd", "dyd", "ddyd") for j in JOINTS),
    *(dict(name=f"{p}[{j}]", causality="parameter", variability="fixed", type="Real",
           unit=_UNITS[p], start=_DEFAULTS[p][j - 1],
           description=f"{_TEXT[p]} of yd_{j} ({_S4})")
      for p in PARAMS for j in JOINTS),
)


def param_names(name: str) -> tuple[str, ...]:
    """FMI names of one parameter family, e.g. ("amp[1]", "amp[2]")."""
    return tuple(f"{name}[{j}]" for j in JOINTS)
