"""Plant FMU interface, declared once: read by the wrapper, build_fmus.py and the tests."""

MODEL_NAME = "Plant"
DESCRIPTION = ("Two-link planar manipulator, M(q) ddq + C(q, dq) dq + G(q) = tau + tau_ext "
               "(Zhang et al. 2022, eq. 8, 47-50, Table 1)")
DEFAULT_EXPERIMENT = dict(start=0.0, stop=2.0, step=1e-3)
ENUMERATIONS: dict[str, tuple[str, ...]] = {}
CAN_GET_AND_SET_STATE = True

_T1 = "Table 1"


def _p(name: str, start: float, unit: str, description: str) -> dict:
    return dict(name=name, causality="parameter", variability="fixed", type="Real",
                unit=unit, start=start, description=description)


VARIABLES = (
    dict(name="tau[1]", causality="input", variability="continuous", type="Real",
         unit="N.m", start=0.0, description="Torque delivered by actuator 1"),
    dict(name="tau[2]", causality="input", variability="continuous", type="Real",
         unit="N.m", start=0.0, description="Torque delivered by actuator 2"),
    dict(name="tau_ext[1]", causality="input", variability="continuous", type="Real",
         unit="N.m", start=0.0, description="External disturbance torque Lambda_1 on joint 1"),
    dict(name="tau_ext[2]", causality="input", variability="continuous", type="Real",
         unit="N.m", start=0.0, description="External disturbance torque Lambda_2 on joint 2"),
    dict(name="q[1]", causality="output", variability="continuous", type="Real",
         unit="rad", description="Joint 1 angle (from the horizontal)", depends_on=()),
    dict(name="q[2]", causality="output", variability="continuous", type="Real",
         unit="rad", description="Joint 2 angle (relative to link 1)", depends_on=()),
    dict(name="dq[1]", causality="output", variability="continuous", type="Real",
         unit="rad/s", description="Joint 1 angular velocity", depends_on=()),
    dict(name="dq[2]", causality="output", variability="continuous", type="Real",
         unit="rad/s", description="Joint 2 angular velocity", depends_on=()),
    _p("m1", 2.00, "kg", f"Mass of link 1 ({_T1})"),
    _p("m2", 0.85, "kg", f"Mass of link 2 ({_T1})"),
    _p("l1", 0.35, "m", f"Length of link 1 ({_T1})"),
    _p("l2", 0.31, "m", f"Length of link 2 ({_T1})"),
    _p("lc1", 0.175, "m", "Distance joint 1 to centre of mass of link 1 (l1/2)"),
    _p("lc2", 0.155, "m", "Distance joint 2 to centre of mass of link 2 (l2/2)"),
    _p("I1", 0.25 * 2.00 * 0.35**2, "kg.m2", f"Moment of inertia of link 1, m1 l1^2/4 ({_T1})"),
    _p("I2", 0.25 * 0.85 * 0.31**2, "kg.m2", f"Moment of inertia of link 2, m2 l2^2/4 ({_T1})"),
    _p("g", 9.81, "m/s2", "Gravitational acceleration"),
    _p("q0[1]", 0.0, "rad", "Initial q1 (eq. 51)"),
    _p("q0[2]", 1.0, "rad", "Initial q2 (eq. 51)"),
    _p("dq0[1]", 1.0, "rad/s", "Initial dq1 (eq. 51)"),
    _p("dq0[2]", 0.0, "rad/s", "Initial dq2 (eq. 51)"),
    _p("h_max", 1e-3, "s", "Longest internal RK4 substep; a step h takes ceil(h/h_max) substeps"),
    dict(name="paper_eq50", causality="parameter", variability="fixed", type="Boolean",
         start=False, description="Use eq. 50 as printed (G11 with m1*lc2, C12 with dq1) "
         "instead of the correct Euler-Lagrange terms"),
)

#: Declared ranges (FMI ``min``/``max``, name -> (min, max), None = open), so that an
#: importer can refuse a value before instantiation; the build writes them into the model
#: descriptions. The model's check states the exact rule: ``min = 0`` stands for "> 0"
#: where zero is refused too.
RANGES = {n: (0.0, None) for n in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "h_max")}


INPUTS_TAU = ("tau[1]", "tau[2]")
INPUTS_EXT = ("tau_ext[1]", "tau_ext[2]")
STATES = ("q[1]", "q[2]", "dq[1]", "dq[2]")
INITIAL = ("q0[1]", "q0[2]", "dq0[1]", "dq0[2]")
PARAMS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")

#: Model Exchange (ftcosim.fmubuild.me_description): the outputs q, dq are the continuous
#: states; der(q) = dq, der(dq) = M(q)^-1 (tau + tau_ext - C(q, dq) dq - G(q)) (eq. 8).
_ALL = (*STATES, *INPUTS_TAU, *INPUTS_EXT)
ME_STATES = (
    dict(name="q[1]", depends_on=("dq[1]",)),
    dict(name="q[2]", depends_on=("dq[2]",)),
    dict(name="dq[1]", depends_on=_ALL),
    dict(name="dq[2]", depends_on=_ALL),
)
