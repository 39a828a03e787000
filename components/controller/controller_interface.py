"""Controller FMU interface, declared once: read by the wrapper, build_fmus.py and the tests.

No imports from the model on purpose: this file is bundled at the top level of the FMU and
also imported as ``components.controller.controller_interface``; the tests check that the
defaults here equal ``ControllerParams()``, ``PlantParams()`` and ``ActuatorParams()`` and
that ``ControlMode`` equals ``controller_model.MODES``.
"""
from __future__ import annotations

import math

MODEL_NAME = "Controller"
DESCRIPTION = ("Backstepping fault-tolerant controller with barrier Lyapunov function, "
               "RBF networks, disturbance observer, finite-time DSC filter and Nussbaum "
               "gain; model-based and PD comparison modes (Zhang et al. 2022, Sec. 3-4)")
DEFAULT_EXPERIMENT = dict(start=0.0, stop=20.0, step=1e-3)
#: Enumeration items in value order 1..5 (must equal controller_model.MODES).
ENUMERATIONS: dict[str, tuple[str, ...]] = {
    "ControlMode": ("ffdsc", "fdsc", "uncompensated", "mb", "pd")}
CAN_GET_AND_SET_STATE = True

JOINTS = (1, 2)


def _j(name: str) -> tuple[str, str]:
    return (f"{name}[1]", f"{name}[2]")


Q, DQ, YD, DYD, DDYD, TAU_SD, PHI = (_j(n) for n in ("q", "dq", "yd", "dyd", "ddyd",
                                                      "tau_sd", "phi"))
INPUTS = (*Q, *DQ, *YD, *DYD, *DDYD, *TAU_SD, *PHI)
V, E1, B1, A2O, LAMBDA_HAT, CHI = (_j(n) for n in ("v", "e1", "b1", "a2O", "Lambda_hat",
                                                    "chi"))

# Joint-indexed controller constants: ControllerParams field -> (start, unit, text).
# The FMI name of entry i is "<field>[i]".
JOINT_PARAMS: dict[str, tuple[tuple[float, float], str | None, str]] = {
    "K1": ((7.0, 3.0), "1/s", "Virtual-control gain K1 of eq. 16 (Sec. 4.1)"),
    "K2": ((10.0, 5.0), "N.m.s/rad", "Gain K2 of eq. 23/27 (Sec. 4.1)"),
    "K3": ((15.0, 10.0), "1/s", "Gain K3 of eq. 39 (Sec. 4.1)"),
    "sigma": ((0.01, 0.01), "1", "sigma-modification of the W update, eq. 30 (eq. 53)"),
    "sigma_tau": ((0.02, 0.02), "1", "sigma-modification of the W_tau update, eq. 31 (eq. 53)"),
    "rbf_tau_scale": ((1.0 / 13.0, 1.0 / 10.0), "1/N.m",
                      "Z_tau uses tau_SD times this (1/u_M: every input in [-1, 1]; open)"),
    "Gamma_d": ((20.0, 20.0), None, "Disturbance-observer gain of eq. 26 (open)"),
    "delta_d": ((0.1, 0.1), "1", "Disturbance-observer leakage of eq. 26, > 1/Gamma_d (open)"),
    "gamma_chi": ((1e-4, 1e-4), None, "Nussbaum adaptation gain of eq. 38 (open)"),
    "chi0": ((-2.0 * math.pi, -2.0 * math.pi), "1", "Nussbaum initial chi(0) (open)"),
    "chi_min": ((-7.5, -7.5), "1", "chi is projected onto [chi_min, chi_max] where N > 0"),
    "chi_max": ((-5.0, -5.0), "1", "chi is projected onto [chi_min, chi_max] where N > 0"),
    "Kp": ((150.0, 20.0), "N.m/rad", "PD proportional gain (Sec. 4.4)"),
    "Kd": ((50.0, 20.0), "N.m.s/rad", "PD derivative gain (Sec. 4.4)"),
    "Lambda_bar": ((1.5, 1.0), "N.m", "Disturbance bound of eq. 23 (sup |Lambda|; open)"),
    "v0": ((0.0, 0.0), "N.m", "Initial auxiliary actuator command v(0) of eq. 13 (open)"),
}
# Scalar Real controller constants: ControllerParams field -> (start, unit, text).
SCALAR_PARAMS: dict[str, tuple[float, str | None, str]] = {
    "c": (2.0, "1/s", "Auxiliary-system pole c of eq. 13 (Sec. 4.1)"),
    "alpha2": (40.0, "1/s", "Linear gain of the DSC filter eq. 37 (Sec. 4.2)"),
    "beta2": (40.0, None, "Finite-time gain of the filter eq. 37 (Sec. 4.2; fdsc uses 0)"),
    "b_a": (0.8, "rad", "Barrier b1 = b_a exp(-b_l t) + b_inf (Sec. 4.2)"),
    "b_l": (5.0, "1/s", "Barrier decay rate (Sec. 4.2)"),
    "b_inf": (0.2, "rad", "Barrier final value (Sec. 4.2)"),
    "Gamma": (10.0, None, "Learning rate of W, eq. 30 (eq. 53)"),
    "Gamma_tau": (50.0, None, "Learning rate of W_tau, eq. 31 (eq. 53)"),
    "rbf_width": (2.0, "1", "RBF width eta of eq. 3 (open; = spacing of the centres)"),
    "rbf_centre": (1.0, "1", "RBF centres at +-rbf_centre per input, 2^8 = 256 (Sec. 4.3)"),
    "leak_sign_d": (-1.0, "1", "Sign of the leakage in eq. 26: -1 stable, +1 as printed"),
    "sign_W": (1.0, "1", "+1: eq. 30 as printed, -Gamma (S e2 + sigma W)"),
    "sign_Wtau": (1.0, "1", "+1: eq. 31 as printed, -Gamma_tau (S_tau e2 + sigma_tau W_tau)"),
    "sgn_width": (0.01, "rad/s", "sgn(e2) of eq. 23 is tanh(e2/sgn_width); 0 = sign (open)"),
    "barrier_floor": (1e-3, "1", "b1^2 - e1^2 is floored at barrier_floor*b1^2 (finite)"),
    "freeze_sat": (0.0, "1", "Not in the paper; 0 = off: W, W_tau of joint i are frozen while "
                   "|tau_sd_i| >= freeze_sat*u_M_i (conditional adaptation)"),
}
# Nominal robot model (eq. 50, Table 1) for the mb mode, same names as the Plant FMU.
NOMINAL_PARAMS: dict[str, tuple[float, str, str]] = {
    "m1": (2.00, "kg", "Nominal mass of link 1 (Table 1)"),
    "m2": (0.85, "kg", "Nominal mass of link 2 (Table 1)"),
    "l1": (0.35, "m", "Nominal length of link 1 (Table 1)"),
    "l2": (0.31, "m", "Nominal length of link 2 (Table 1)"),
    "lc1": (0.175, "m", "Nominal centre-of-mass distance of link 1 (l1/2)"),
    "lc2": (0.155, "m", "Nominal centre-of-mass distance of link 2 (l2/2)"),
    "I1": (0.25 * 2.00 * 0.35**2, "kg.m2", "Nominal inertia of link 1, m1 l1^2/4 (Table 1)"),
    "I2": (0.25 * 0.85 * 0.31**2, "kg.m2", "Nominal inertia of link 2, m2 l2^2/4 (Table 1)"),
    "g": (9.81, "m/s2", "Gravitational acceleration"),
}
# Nominal actuator (eq. 11-12, Sec. 4.2) for p_SD of eq. 39, same names as the Actuator FMU.
ACTUATOR_PARAMS: dict[str, tuple[tuple[float, float], str | None, str]] = {
    "u_M": ((13.0, 10.0), "N.m", "Saturation bound of tau_sd (eq. 11)"),
    "k": ((1.0, 1.0), None, "Dead-zone slope (eq. 12)"),
    "r": ((2.0, 3.0), "1/N.m", "Dead-zone corner smoothness (eq. 12)"),
    "zeta_l": ((2.0, 1.0), "N.m", "Left dead-zone point (eq. 12)"),
    "zeta_r": ((10.0, 3.0), "N.m", "Right dead-zone point (eq. 12)"),
}
INTEGER_PARAMS: dict[str, tuple[int, str]] = {
    "ft_p": (15, "Exponent denominator p of the finite-time filter eq. 37 (odd, Sec. 4.2)"),
    "ft_q": (11, "Exponent numerator q of eq. 37 (odd, q < p, Sec. 4.2)"),
}

#: The switch of the control laws, and the laws each parameter acts in (can change the
#: command v), for the parameters that do not act in all five; a joint-indexed field
#: stands for both elements. The build writes the table into the model descriptions
#: (ftcosim.fmubuild.selfdoc.add_mode_annotation), so that ``ftcosim check`` can warn
#: about a value set for a parameter the chosen mode does not use;
#: tests/test_mode_warnings.py holds every entry against the FMU. b_a, b_l, b_inf (b1 is
#: an output) and h_max (the sample grid of pd under Model Exchange) act in every mode.
#: Left out on purpose, so no warning: the nominal robot model of mb (m1 ... g but l2,
#: paper_eq50), which scenarios set with the plant's whatever the mode, so that a switch
#: to mb finds it (scenarios/paper.toml, reproduce --plant-model).
MODE_SWITCH = "mode"
_BUT_PD = ("ffdsc", "fdsc", "uncompensated", "mb")
_NETWORK = ("ffdsc", "fdsc", "uncompensated")   # the RBF network W and the observer
_FAULT_NETWORK = ("ffdsc", "fdsc")               # W_tau
_FINITE_TIME = ("ffdsc", "uncompensated", "mb")  # beta2 != 0: fdsc uses beta2 = 0
ACTS_IN: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(("K1", "K2", "K3", "c", "alpha2", "gamma_chi", "chi0", "chi_min",
                     "chi_max", "v0", "a2O_from_a2I", "barrier_floor", *ACTUATOR_PARAMS),
                    _BUT_PD),
    **dict.fromkeys(("beta2", "ft_p", "ft_q"), _FINITE_TIME),
    **dict.fromkeys(("Gamma", "sigma", "sign_W", "rbf_width", "rbf_centre", "freeze_sat",
                     "Gamma_d", "delta_d", "leak_sign_d"), _NETWORK),
    **dict.fromkeys(("Gamma_tau", "sigma_tau", "sign_Wtau", "rbf_tau_scale"),
                    _FAULT_NETWORK),
    **dict.fromkeys(("Lambda_bar", "sgn_width"), ("mb",)),
    "l2": (),  # in no mode: M, C and G of eq. 50 use l1, lc1 and lc2 only
    **dict.fromkeys(("Kp", "Kd"), ("pd",)),
}


def names(field: str) -> tuple[str, str]:
    """FMI names of a joint-indexed parameter."""
    return _j(field)


def _row(name: str, causality: str, variability: str, type_: str, description: str,
         unit: str | None = None, start=None, depends_on=None, declared_type=None) -> dict:
    row = dict(name=name, causality=causality, variability=variability, type=type_,
               description=description)
    if unit:
        row["unit"] = unit
    if start is not None:
        row["start"] = start
    if depends_on is not None:
        row["depends_on"] = depends_on
    if declared_type is not None:
        row["declared_type"] = declared_type
    return row


def _inputs() -> list[dict]:
    spec = (("q", "rad", "Measured joint angle"), ("dq", "rad/s", "Measured joint velocity"),
            ("yd", "rad", "Desired joint angle"), ("dyd", "rad/s", "Desired joint velocity"),
            ("ddyd", "rad/s2", "Desired joint acceleration"),
            ("tau_sd", "N.m", "Healthy actuator torque tau_SD measured (eq. 11, 21)"),
            ("phi", "N.m", "Measured fault torque (used by mode mb only, eq. 23)"))
    return [_row(f"{n}[{i}]", "input", "continuous", "Real", f"{text} {i}", unit, 0.0)
            for n, unit, text in spec for i in JOINTS]


def _outputs() -> list[dict]:
    rows = []
    for i in JOINTS:
        rows.append(_row(f"v[{i}]", "output", "continuous", "Real",
                         f"Actuator command v_{i}: the state of eq. 13, or in mode pd the PD "
                         "torque of the inputs held over the last step", "N.m", depends_on=()))
    for i in JOINTS:
        rows.append(_row(f"e1[{i}]", "output", "continuous", "Real",
                         f"Tracking error q_{i} - yd_{i} (eq. 14) of the current inputs", "rad",
                         depends_on=(f"q[{i}]", f"yd[{i}]")))
    for i in JOINTS:
        rows.append(_row(f"b1[{i}]", "output", "continuous", "Real",
                         f"Output constraint b1_{i}(t) = b_a exp(-b_l t) + b_inf", "rad",
                         depends_on=()))
    rows.append(_row("constraint_margin", "output", "continuous", "Real",
                     "min_i (b1 - |e1_i|)/b1 of the current inputs: 1 on the reference, "
                     "<= 0 when the barrier is reached", "1", depends_on=(*Q, *YD)))
    rows.append(_row("barrier_reached", "output", "discrete", "Boolean",
                     "True once |e1_i| >= b1 was met at a step (latched; warned once)",
                     depends_on=()))
    rows.append(_row("norm_W", "output", "continuous", "Real",
                     "Frobenius norm of the 256 x 2 weights W (eq. 30)", "1", depends_on=()))
    rows.append(_row("norm_Wtau", "output", "continuous", "Real",
                     "Frobenius norm of the 256 x 2 weights W_tau (eq. 31)", "1", depends_on=()))
    for n, unit, text in (("a2O", "N.m", "DSC filter output a2O (eq. 37)"),
                          ("Lambda_hat", "N.m", "Disturbance estimate (eq. 26)"),
                          ("chi", "1", "Nussbaum argument chi (eq. 38)")):
        rows += [_row(f"{n}[{i}]", "output", "continuous", "Real", f"{text}, joint {i}", unit,
                      depends_on=()) for i in JOINTS]
    return rows


def _parameters() -> list[dict]:
    rows = [_row("mode", "parameter", "fixed", "Enumeration",
                 "Control law: ffdsc (eq. 27, default), fdsc (beta2 = 0), uncompensated "
                 "(W_tau off), mb (eq. 23), pd (Sec. 4.4)", start=1,
                 declared_type="ControlMode")]
    for field, (start, unit, text) in JOINT_PARAMS.items():
        rows += [_row(f"{field}[{i}]", "parameter", "fixed", "Real", f"{text}, joint {i}",
                      unit, start[i - 1]) for i in JOINTS]
    for field, (start, unit, text) in SCALAR_PARAMS.items():
        rows.append(_row(field, "parameter", "fixed", "Real", text, unit, start))
    for field, (start, text) in INTEGER_PARAMS.items():
        rows.append(_row(field, "parameter", "fixed", "Integer", text, start=start))
    rows.append(_row("a2O_from_a2I", "parameter", "fixed", "Boolean",
                     "a2O(0) = a2I(0) as eq. 37 states; False: a2O(0) = 0 as Sec. 4.2 states",
                     start=False))
    for field, (start, unit, text) in NOMINAL_PARAMS.items():
        rows.append(_row(field, "parameter", "fixed", "Real", text, unit, start))
    rows.append(_row("paper_eq50", "parameter", "fixed", "Boolean",
                     "Nominal model uses eq. 50 as printed (G11 with m1*lc2, C12 with dq1)",
                     start=False))
    for field, (start, unit, text) in ACTUATOR_PARAMS.items():
        rows += [_row(f"{field}[{i}]", "parameter", "fixed", "Real",
                      f"Nominal actuator: {text}, joint {i}", unit, start[i - 1])
                 for i in JOINTS]
    rows.append(_row("h_max", "parameter", "fixed", "Real",
                     "Longest internal substep: a step h takes ceil(h/h_max) Heun substeps",
                     "s", 1e-3))
    return rows


_POSITIVE = ("K1", "K2", "K3", "sigma", "sigma_tau", "Gamma_d", "Kp", "Kd", "c", "alpha2",
             "b_inf", "Gamma", "Gamma_tau", "rbf_width", "rbf_centre", "rbf_tau_scale",
             "m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "u_M", "k", "r", "h_max")
_NONNEG = ("delta_d", "gamma_chi", "Lambda_bar", "beta2", "b_a", "b_l", "sgn_width",
           "freeze_sat", "zeta_l", "zeta_r")
_SIGNS = ("leak_sign_d", "sign_W", "sign_Wtau")
#: Declared ranges (FMI ``min``/``max``, name -> (min, max), None = open), so that an
#: importer can refuse a value before instantiation; the build writes them into the model
#: descriptions. The model's check states the exact rule: ``min = 0`` stands for "> 0"
#: where zero is refused too.
RANGES: dict = {"mode": (1, len(ENUMERATIONS["ControlMode"])), "ft_p": (1, None),
                "ft_q": (1, None), "barrier_floor": (0.0, 1.0)}
for _field in (*_POSITIVE, *_NONNEG):
    for _name in ((_field,) if _field in SCALAR_PARAMS or _field in NOMINAL_PARAMS
                  or _field == "h_max" else names(_field)):
        RANGES[_name] = (0.0, None)
for _field in _SIGNS:
    RANGES[_field] = (-1.0, 1.0)


VARIABLES = tuple(_inputs() + _outputs() + _parameters())

# -- Model Exchange (ftcosim.fmubuild.me_description; components/controller/README.md) -----
NODES = 256
#: Continuous states in the C model's order (controller_model.STATE_LAYOUT): v, a2O,
#: Lambda_hat, chi (2 each), then W and W_tau (256 x 2, row-major: node n, joint j).
_HEAD = (("v", "N.m", "Command v (Nussbaum filter, eq. 38)"),
         ("a2O", "N.m", "DSC filter output a2O (eq. 37)"),
         ("Lambda_hat", "N.m", "Disturbance estimate Lambda_hat (eq. 26)"),
         ("chi", "1", "Nussbaum argument chi (eq. 38)"))
_E2 = {j: (f"q[{j}]", f"dq[{j}]", f"yd[{j}]", f"dyd[{j}]") for j in JOINTS}
_S_Z = (*Q, *DQ, *YD, *DYD, *DDYD)           # S(Z): Z = (q, dq, a1, da1)
_S_ZTAU = (*Q, *DQ, *YD, *DYD, *TAU_SD)      # S(Z_tau) and e2 (Z_tau = (q, dq, e1, tau_sd))


def _w(net: str, n: int, j: int) -> str:
    return f"state.{net}[{n},{j}]"


def _head_deps(j: int, own: tuple[str, ...]) -> tuple[str, ...]:
    nets = tuple(_w(net, n, j) for net in ("W", "W_tau") for n in range(1, NODES + 1))
    return (*own, *nets, *INPUTS)


def _me_states() -> tuple[dict, ...]:
    head = {name: {j: f"state.{name}[{j}]" for j in JOINTS} for name, _, _ in _HEAD}
    own = {j: (head["v"][j], head["a2O"][j], head["Lambda_hat"][j], head["chi"][j])
           for j in JOINTS}
    deps = {"v": lambda j: _head_deps(j, own[j]),
            "a2O": lambda j: _head_deps(j, (head["a2O"][j], head["Lambda_hat"][j])),
            "Lambda_hat": lambda j: (head["Lambda_hat"][j], *_E2[j]),
            "chi": lambda j: _head_deps(j, own[j])}
    states = [dict(name=head[name][j], unit=unit, nominal=1.0,
                   description=f"{text}, joint {j}", depends_on=deps[name](j))
              for name, unit, text in _HEAD for j in JOINTS]
    for net, inputs in (("W", _S_Z), ("W_tau", _S_ZTAU)):
        for n in range(1, NODES + 1):
            for j in JOINTS:
                states.append(dict(
                    name=_w(net, n, j), unit="1", nominal=1.0,
                    description=f"Weight of RBF node {n} for joint {j} ({net}, eq. "
                    f"{30 if net == 'W' else 31})",
                    depends_on=(_w(net, n, j), *inputs, f"tau_sd[{j}]")))
    return tuple(states)


ME_STATES = _me_states()
#: Event indicators, in the C model's order (their zero crossings are state events).
ME_EVENT_INDICATORS = tuple(
    [dict(name=f"z_barrier[{j}]", depends_on=(f"q[{j}]", f"yd[{j}]"),
          description=f"b1(t) - |e1_{j}|: the output constraint is met (barrier_reached)")
     for j in JOINTS]
    + [dict(name=f"z_guard[{j}]", depends_on=(f"q[{j}]", f"yd[{j}]"),
            description=f"(1 - barrier_floor) b1^2 - e1_{j}^2: the barrier guard clamps")
       for j in JOINTS]
    + [dict(name=f"z_freeze[{j}]", depends_on=(f"tau_sd[{j}]",),
            description=f"|tau_sd_{j}| - freeze_sat u_M_{j}: the weight updates of joint "
            f"{j} freeze (1 while freeze_sat = 0)") for j in JOINTS]
    + [dict(name=f"z_chi_min[{j}]", depends_on=(f"state.chi[{j}]",),
            description=f"chi_{j} - chi_min_{j}: the projection of chi holds") for j in JOINTS]
    + [dict(name=f"z_chi_max[{j}]", depends_on=(f"state.chi[{j}]",),
            description=f"chi_max_{j} - chi_{j}: the projection of chi holds") for j in JOINTS]
    + [dict(name=f"z_sign[{j}]", depends_on=_E2[j],
            description=f"e2_{j}: sign(e2) switches (mode mb with sgn_width = 0; else 1)")
       for j in JOINTS])
#: Outputs that read states (beside the inputs the table names).
ME_OUTPUT_STATES = {
    **{f"{name}[{j}]": (f"state.{name}[{j}]",) for name, _, _ in _HEAD for j in JOINTS},
    "norm_W": tuple(_w("W", n, j) for n in range(1, NODES + 1) for j in JOINTS),
    "norm_Wtau": tuple(_w("W_tau", n, j) for n in range(1, NODES + 1) for j in JOINTS),
}
