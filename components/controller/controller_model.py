"""Backstepping fault-tolerant control law of Zhang et al. 2022 (Section 3, eq. 13-39).

Pure functions and small classes over numpy arrays, no FMI. The module imports nothing
from the plant or actuator packages: the nominal model (M, C, G of eq. 50, for the
model-based mode) and the actuator slope p_SD (eq. 39) are passed in as a
:class:`Nominal` made with :func:`make_nominal` from whatever plant/actuator modules
the caller has (``components.plant.plant_model`` in the package, ``plant_model`` as a
top-level module inside the FMU).

Modes (``ControllerParams.mode``):

* ``ffdsc``  F-FDSC, eq. 27 with both networks, disturbance observer eq. 26, finite-time
  filter eq. 37, Nussbaum eq. 38-39.
* ``fdsc``   F-DSC: the same with beta2 = 0 (linear first-order DSC filter).
* ``uncompensated``  ffdsc with the fault network W_tau switched off (held at zero).
* ``mb``     model-based eq. 23: nominal C a1 + G + M da1, Lambda_bar sgn(e2) and the
  measured fault phi, with the same filter and Nussbaum stage.
* ``pd``     Sec. 4.4: v = -Kp e1 - Kd de1 sent through the actuator (no states).

The continuous state is one flat vector, see :data:`STATE_LAYOUT`:
v (2), a2O (2), Lambda_hat (2), chi (2), W (256 x 2, row-major), W_tau (256 x 2).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

__all__ = [
    "MODES",
    "ControllerParams",
    "Nominal",
    "make_nominal",
    "ControlLaw",
    "Inputs",
    "fractional_power",
    "nussbaum",
    "barrier",
    "rbf_centres",
    "pd_law",
]

#: Modes, in the order of the FMI enumeration values 1..5.
MODES = ("ffdsc", "fdsc", "uncompensated", "mb", "pd")

N_JOINTS = 2


@dataclass(frozen=True)
class ControllerParams:
    """Every constant of the control law. Defaults: Sec. 4 where the paper gives a value,
    otherwise the choice recorded in docs/paper-notes.md."""

    mode: str = "ffdsc"
    # Section 4.1/4.2 gains
    K1: tuple[float, ...] = (7.0, 3.0)
    K2: tuple[float, ...] = (10.0, 5.0)
    K3: tuple[float, ...] = (15.0, 10.0)
    c: float = 2.0                      # eq. 13
    p: float = 15.0                     # eq. 37, odd, p > q > 0
    q: float = 11.0
    alpha2: float = 40.0
    beta2: float = 40.0
    # barrier b1 = b_a exp(-b_l t) + b_inf (Sec. 4.2)
    b_a: float = 0.8
    b_l: float = 5.0
    b_inf: float = 0.2
    # networks (eq. 3, 30, 31, 53); centres at +-rbf_centre per coordinate (2^8 = 256)
    Gamma: float = 10.0
    sigma: tuple[float, ...] = (0.01, 0.01)
    Gamma_tau: float = 50.0
    sigma_tau: tuple[float, ...] = (0.02, 0.02)
    rbf_width: float = 2.0              # eta of eq. 3 (open)
    rbf_centre: float = 1.0             # centres mu_k in {-c, +c}^8 (open, Sec. 4.3)
    rbf_tau_scale: tuple[float, ...] = (1.0 / 13.0, 1.0 / 10.0)  # Z_tau uses tau_SD * scale

    # disturbance observer eq. 26 (open)
    Gamma_d: tuple[float, ...] = (20.0, 20.0)
    delta_d: tuple[float, ...] = (0.1, 0.1)
    leak_sign_d: float = -1.0           # -1: e2 - delta Lambda_hat; +1: eq. 26 as printed
    # update-law signs (+1 = eq. 30 / 31 as printed: -Gamma [S e2 + sigma W])
    sign_W: float = 1.0
    sign_Wtau: float = 1.0
    # Nussbaum eq. 38 (open)
    gamma_chi: tuple[float, ...] = (1e-4, 1e-4)
    chi0: tuple[float, ...] = (-2.0 * math.pi, -2.0 * math.pi)
    # projection of chi onto [chi_min, chi_max] (N > 0 there); +-1e300 switches it off
    chi_min: tuple[float, ...] = (-7.5, -7.5)
    chi_max: tuple[float, ...] = (-5.0, -5.0)
    # PD, Sec. 4.4
    Kp: tuple[float, ...] = (150.0, 20.0)
    Kd: tuple[float, ...] = (50.0, 20.0)
    # model-based eq. 23 (open)
    Lambda_bar: tuple[float, ...] = (1.5, 1.0)
    sgn_width: float = 0.01             # sgn(e2) ~ tanh(e2 / width); 0 = discontinuous sign
    # initial conditions (Sec. 4.2/4.3: a2O(0) = 0, Lambda_hat(0) = 0, W(0) = 0)
    v0: tuple[float, ...] = (0.0, 0.0)
    a2O_from_a2I: bool = False          # True: a2O(0) = a2I(0) as eq. 37 states
    # barrier guard: b1^2 - e1^2 is floored at barrier_floor * b1^2
    barrier_floor: float = 1e-3
    # conditional adaptation (not in the paper; 0 = off): W, W_tau of joint i are frozen
    # while |tau_SD_i| >= freeze_sat * u_M_i
    freeze_sat: float = 0.0

    def problems(self) -> list[str]:
        """Every rule the parameters break, one message each (empty when valid)."""
        found: list[str] = []
        if self.mode not in MODES:
            found.append(f"parameter mode = {self.mode!r} must be one of {', '.join(MODES)}")
        for f in fields(self):
            if f.name in ("mode", "a2O_from_a2I"):
                continue
            found += _field_problems(f.name, getattr(self, f.name))
        for name in ("p", "q"):
            x = getattr(self, name)
            if math.isfinite(x) and (x != int(x) or int(x) % 2 == 0):
                found.append(f"parameter {name} = {x!r} must be an odd integer (Lemma 2)")
        if not self.q < self.p:
            found.append(f"parameter q = {self.q!r} must be < p = {self.p!r} (Lemma 2)")
        if not found:
            for i in range(N_JOINTS):
                if not self.chi_min[i] <= self.chi0[i] <= self.chi_max[i]:
                    found.append(f"parameter chi0[{i + 1}] = {self.chi0[i]!r} must lie in "
                                 f"[chi_min, chi_max] = [{self.chi_min[i]!r}, "
                                 f"{self.chi_max[i]!r}]")
        if self.barrier_floor >= 1.0:
            found.append(f"parameter barrier_floor = {self.barrier_floor!r} must be < 1")
        return found

    def check(self) -> None:
        """Raise ValueError naming every parameter that breaks its rule."""
        found = self.problems()
        if found:
            raise ValueError(f"{len(found)} invalid controller parameter(s): "
                             + "; ".join(found))

    def with_(self, **changes: Any) -> ControllerParams:
        """A copy with some fields changed (unknown names raise TypeError)."""
        return replace(self, **changes)


_POSITIVE = frozenset(("K1", "K2", "K3", "sigma", "sigma_tau", "Gamma_d", "Kp", "Kd", "c",
                        "p", "q", "alpha2", "b_inf", "Gamma", "Gamma_tau", "rbf_width",
                        "rbf_centre", "rbf_tau_scale", "barrier_floor"))
_NONNEG = frozenset(("delta_d", "gamma_chi", "Lambda_bar", "beta2", "b_a", "b_l",
                     "sgn_width", "freeze_sat"))
_SIGNS = frozenset(("leak_sign_d", "sign_W", "sign_Wtau"))


def _field_problems(name: str, value: Any) -> list[str]:
    per_joint = isinstance(value, tuple)
    if per_joint and len(value) != N_JOINTS:
        return [f"parameter {name} = {value!r} must have {N_JOINTS} entries"]
    found = []
    for i, x in enumerate(value if per_joint else (value,), start=1):
        label = f"{name}[{i}]" if per_joint else name
        if not math.isfinite(x):
            found.append(f"parameter {label} = {x!r} must be finite")
        elif name in _POSITIVE and not x > 0.0:
            found.append(f"parameter {label} = {x!r} must be > 0")
        elif name in _NONNEG and x < 0.0:
            found.append(f"parameter {label} = {x!r} must be >= 0")
        elif name in _SIGNS and x not in (-1.0, 1.0):
            found.append(f"parameter {label} = {x!r} must be -1 or +1")
    return found


@dataclass(frozen=True)
class Nominal:
    """What the control law knows about the robot and the actuator.

    ``mcg(q, dq) -> (M, C, G)`` is the nominal model of eq. 50 (used by ``mb`` only);
    ``p_sd(v) -> d tau_SD / d v`` is the actuator slope of eq. 39.
    """

    mcg: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
    p_sd: Callable[[np.ndarray], np.ndarray]
    u_M: tuple[float, ...] = (math.inf, math.inf)  # saturation bounds (for freeze_sat)


def make_nominal(plant_model: Any, actuator_model: Any, plant_params: Any,
                 actuator_params: Any) -> Nominal:
    """Bind the plant module's M, C, G and the actuator module's p_sd to their parameters."""
    mm, cm, gv = plant_model.mass_matrix, plant_model.coriolis_matrix, plant_model.gravity
    psd = actuator_model.p_sd
    psd1 = getattr(actuator_model, "p_sd_scalar", None)

    def mcg(q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return mm(q, plant_params), cm(q, dq, plant_params), gv(q, plant_params)

    if psd1 is None:
        def p_sd(v: np.ndarray) -> np.ndarray:
            return psd(v, actuator_params)
    else:  # the plain-float twin is ~10x cheaper on two joints
        joints = list(zip(actuator_params.u_M, actuator_params.k, actuator_params.r,
                          actuator_params.zeta_l, actuator_params.zeta_r))

        def p_sd(v: np.ndarray) -> np.ndarray:
            vv = v.tolist()
            return np.array([psd1(vv[i], *joints[i]) for i in range(len(joints))])

    return Nominal(mcg=mcg, p_sd=p_sd, u_M=tuple(float(x) for x in actuator_params.u_M))


@dataclass
class Inputs:
    """Measured signals, one entry per joint."""

    q: np.ndarray
    dq: np.ndarray
    yd: np.ndarray
    dyd: np.ndarray
    ddyd: np.ndarray
    tau_sd: np.ndarray
    phi: np.ndarray


def fractional_power(x: np.ndarray, q: float, p: float) -> np.ndarray:
    """x^(q/p) for odd p and q, i.e. the real odd root: sign(x) |x|^(q/p).

    >>> float(fractional_power(np.array(-1.0), 11, 15))
    -1.0
    """
    return np.sign(x) * np.abs(x) ** (q / p)


def nussbaum(chi: np.ndarray) -> np.ndarray:
    """Nussbaum function N(chi) = chi^2 cos(chi) of eq. 38."""
    return chi * chi * np.cos(chi)


def barrier(t: float, p: ControllerParams) -> tuple[float, float, float]:
    """b1(t) = b_a exp(-b_l t) + b_inf and its first two time derivatives."""
    e = p.b_a * math.exp(-p.b_l * t)
    return e + p.b_inf, -p.b_l * e, p.b_l * p.b_l * e


def rbf_centres(n_inputs: int, scale: float) -> np.ndarray:
    """All 2^n corners of [-scale, scale]^n, one per row (256 x 8 for n = 8)."""
    k = np.arange(2 ** n_inputs)[:, None]
    bits = (k >> np.arange(n_inputs - 1, -1, -1)[None, :]) & 1
    return scale * (2.0 * bits - 1.0)


def pd_law(e1: np.ndarray, de1: np.ndarray, Kp: np.ndarray, Kd: np.ndarray) -> np.ndarray:
    """Sec. 4.4: v = -Kp e1 - Kd de1 (diagonal gains)."""
    return -Kp * e1 - Kd * de1


# --- state layout -------------------------------------------------------------
_NODES = 256
_SL_V = slice(0, 2)
_SL_A2O = slice(2, 4)
_SL_LH = slice(4, 6)
_SL_CHI = slice(6, 8)
_SL_W = slice(8, 8 + 2 * _NODES)
_SL_WT = slice(8 + 2 * _NODES, 8 + 4 * _NODES)
_SL_NN = slice(8, 8 + 4 * _NODES)
STATE_SIZE = 8 + 4 * _NODES
STATE_LAYOUT = {"v": _SL_V, "a2O": _SL_A2O, "Lambda_hat": _SL_LH, "chi": _SL_CHI,
                "W": _SL_W, "W_tau": _SL_WT}


class ControlLaw:
    """The control law with its constants bound: derivatives and outputs of the state.

    ``rhs(t, x, u)`` is the right-hand side of every controller state; ``v(t, x, u)``
    the actuator command; ``diagnostics`` the signals worth recording. In ``pd`` mode
    the state is unused (derivative zero) and ``v`` is the PD torque.

    The joint-wise arithmetic is done on Python floats and only the two 256-node
    networks on numpy arrays: on 2-vectors numpy's per-call overhead dominates.
    """

    def __init__(self, params: ControllerParams, nominal: Nominal) -> None:
        params.check()
        self.p = params
        self.nominal = nominal
        self.mode = params.mode
        self.K1, self.K2, self.K3 = (list(map(float, k)) for k in (params.K1, params.K2,
                                                                    params.K3))
        self.Kp, self.Kd = np.asarray(params.Kp, float), np.asarray(params.Kd, float)
        self.sigma = np.asarray(params.sigma, float)
        self.sigma_t = np.asarray(params.sigma_tau, float)
        self.Gd, self.dd = list(map(float, params.Gamma_d)), list(map(float, params.delta_d))
        self.gchi = list(map(float, params.gamma_chi))
        self.chi_min, self.chi_max = list(params.chi_min), list(params.chi_max)
        self.Lbar = list(map(float, params.Lambda_bar))
        self.qp = params.q / params.p
        self.beta2 = 0.0 if params.mode == "fdsc" else float(params.beta2)
        self.use_W = params.mode in ("ffdsc", "fdsc", "uncompensated")
        self.use_Wt = params.mode in ("ffdsc", "fdsc")
        # Update laws eq. 30/31 for both networks at once: d(W, W_tau) = gam2 (S e2 + sig2 W)
        g_t = -params.sign_Wtau * params.Gamma_tau if self.use_Wt else 0.0
        self._gam2 = np.array([-params.sign_W * params.Gamma, g_t])[:, None, None]
        self._sig2 = np.stack([np.broadcast_to(self.sigma, (_NODES, 2)),
                               np.broadcast_to(self.sigma_t if self.use_Wt else 0.0 * self.sigma_t,
                                               (_NODES, 2))])
        centres = rbf_centres(8, params.rbf_centre)
        # ||Z - mu||^2 / eta^2 = (|Z|^2 - 2 mu.Z + |mu|^2) / eta^2; shared centres.
        self._mu2 = -2.0 / params.rbf_width**2 * centres          # 256 x 8
        self._mu_sq = float(np.sum(centres[0] ** 2)) / params.rbf_width**2
        self._inv_w2 = 1.0 / params.rbf_width**2

    # -- initial state ---------------------------------------------------------------
    def initial_state(self, t0: float, u: Inputs) -> np.ndarray:
        """State at t0: v(0), a2O(0) (0 or a2I(0)), Lambda_hat = 0, chi0, W = W_tau = 0."""
        x = np.zeros(STATE_SIZE)
        x[_SL_V] = self.p.v0
        x[_SL_CHI] = self.p.chi0
        if self.p.a2O_from_a2I and self.mode != "pd":
            x[_SL_A2O] = self.stage12(t0, x, u)["a2I"]
        return x

    # -- building blocks ---------------------------------------------------------------
    def rbf(self, z: np.ndarray) -> np.ndarray:
        """Gaussian activations S(Z) of eq. 3 for the 256 corner centres."""
        return np.exp(-(self._mu2 @ z + (z @ z) * self._inv_w2 + self._mu_sq))

    def stage1(self, t: float, u: Inputs) -> dict[str, Any]:
        """Step 1 (eq. 14-16): e1, b1, barrier term kb, a1, its analytic derivative, e2.

        b1^2 - e1^2 is floored at ``barrier_floor * b1^2`` so kb stays finite once
        |e1| reaches b1; ``reached`` says whether the floor was hit.
        """
        b1, db1, ddb1 = barrier(t, self.p)
        r = db1 / b1
        rr = ddb1 / b1 - r * r
        b1sq = b1 * b1
        floor = self.p.barrier_floor * b1sq
        q, dq, yd, dyd, ddyd = (u.q.tolist(), u.dq.tolist(), u.yd.tolist(), u.dyd.tolist(),
                                u.ddyd.tolist())
        e1, de1, kb, a1, da1, e2 = [0.0] * 2, [0.0] * 2, [0.0] * 2, [0.0] * 2, [0.0] * 2, \
            [0.0] * 2
        reached = False
        for i in range(2):
            e = q[i] - yd[i]
            de = dq[i] - dyd[i]
            den = b1sq - e * e
            if den <= floor:
                den, reached = floor, True
            a = -self.K1[i] * e + e * r + dyd[i]
            e1[i], de1[i], kb[i], a1[i] = e, de, e / den, a
            da1[i] = -self.K1[i] * de + de * r + e * rr + ddyd[i]
            e2[i] = dq[i] - a
        return {"e1": e1, "de1": de1, "b1": b1, "kb": kb, "a1": a1, "da1": da1, "e2": e2,
                "reached": reached}

    def activations(self, s: dict[str, Any], u: Inputs) -> np.ndarray:
        """S(Z) and S(Z_tau) of eq. 3 as the two columns of a 256 x 2 array (one matmul).

        Z = [x1, x2, a1, da1], Z_tau = [x1, x2, e1, tau_SD * rbf_tau_scale]; ``s`` is
        the result of :meth:`stage1`.
        """
        k = self.p.rbf_tau_scale
        qq, dqq, tsd = u.q.tolist(), u.dq.tolist(), u.tau_sd.tolist()
        a1, da1, e1 = s["a1"], s["da1"], s["e1"]
        zz = np.array([[qq[0], qq[0]], [qq[1], qq[1]], [dqq[0], dqq[0]],
                       [dqq[1], dqq[1]], [a1[0], e1[0]], [a1[1], e1[1]],
                       [da1[0], tsd[0] * k[0]], [da1[1], tsd[1] * k[1]]])
        d2 = self._mu2 @ zz
        d2 += (zz * zz).sum(axis=0) * self._inv_w2 + self._mu_sq
        return np.exp(-d2)

    def stage12(self, t: float, x: np.ndarray, u: Inputs,
                SS: np.ndarray | None = None) -> dict[str, Any]:
        """Steps 1-2: adds the virtual control a2I (eq. 23 or 27) and the activations.

        ``SS`` are activations computed earlier (an FMU step freezes them over the step
        with its held inputs); None computes them here.
        """
        s = self.stage1(t, u)
        e2, kb = s["e2"], s["kb"]
        if self.mode == "mb":
            M, C, G = self.nominal.mcg(u.q, u.dq)
            model = (C @ np.asarray(s["a1"]) + G + M @ np.asarray(s["da1"])).tolist()
            w = self.p.sgn_width
            phi = u.phi.tolist()
            a2I = [0.0, 0.0]
            for i in range(2):
                sgn = math.tanh(e2[i] / w) if w > 0.0 else float(np.sign(e2[i]))
                a2I[i] = (-self.K2[i] * e2[i] - kb[i] + model[i] - self.Lbar[i] * sgn
                          - phi[i])
            s["a2I"] = a2I
            return s
        lh = x[_SL_LH].tolist()
        a2I = [-self.K2[i] * e2[i] - kb[i] - lh[i] for i in range(2)]
        if self.use_W:
            if SS is None:
                SS = self.activations(s, u)
            ww = x[_SL_NN].reshape(2, _NODES, 2)
            f = (SS[:, 0] @ ww[0]).tolist()
            if self.use_Wt:
                ft = (SS[:, 1] @ ww[1]).tolist()
                f = [f[0] + ft[0], f[1] + ft[1]]
            a2I = [a2I[0] + f[0], a2I[1] + f[1]]
            s["SS"] = SS
        s["a2I"] = a2I
        return s

    # -- right-hand side ---------------------------------------------------------------
    def rhs(self, t: float, x: np.ndarray, u: Inputs, psd: np.ndarray | None = None,
            SS: np.ndarray | None = None) -> np.ndarray:
        """d/dt of the state at (t, x) with inputs u.

        ``psd`` is p_SD(v) of eq. 39 and ``SS`` the activations of :meth:`activations`;
        None evaluates them here (an FMU may pass the values of the step start).
        """
        dx = np.zeros(STATE_SIZE)
        if self.mode == "pd":
            return dx
        s = self.stage12(t, x, u, SS)
        e2 = s["e2"]
        if self.use_W:
            ww = x[_SL_NN].reshape(2, _NODES, 2)
            upd = dx[_SL_NN].reshape(2, _NODES, 2)
            np.multiply(s["SS"].T[:, :, None], np.asarray(e2)[None, None, :], out=upd)
            upd += self._sig2 * ww
            upd *= self._gam2
            if self.p.freeze_sat > 0.0:
                tsd = u.tau_sd.tolist()
                for i in range(2):
                    if abs(tsd[i]) >= self.p.freeze_sat * self.nominal.u_M[i]:
                        upd[:, :, i] = 0.0
        head = x[:8].tolist()
        v, a2O, lh, chi = head[0:2], head[2:4], head[4:6], head[6:8]
        if psd is None:
            psd = self.nominal.p_sd(x[_SL_V])
        psd_l = psd.tolist()
        tsd = u.tau_sd.tolist()
        a2I = s["a2I"]
        c, alpha2, beta2, qp = self.p.c, self.p.alpha2, self.beta2, self.qp
        leak = self.p.leak_sign_d
        out = [0.0] * 8
        for i in range(2):
            y2 = a2O[i] - a2I[i]
            da2O = -alpha2 * y2
            if beta2 != 0.0:  # fractional_power() on a float: the real odd root
                da2O -= beta2 * math.copysign(abs(y2) ** qp, y2)
            e3 = tsd[i] - a2O[i]
            wbar = -self.K3[i] * e3 - e2[i] + psd_l[i] * c * v[i] + da2O
            # N(chi) of eq. 38, evaluated at chi projected onto [chi_min, chi_max]
            ch = min(max(chi[i], self.chi_min[i]), self.chi_max[i])
            out[i] = -c * v[i] + ch * ch * math.cos(ch) * wbar
            out[2 + i] = da2O
            if self.mode != "mb":
                out[4 + i] = self.Gd[i] * (e2[i] + leak * self.dd[i] * lh[i])
            dchi = self.gchi[i] * e3 * wbar
            if (chi[i] <= self.chi_min[i] and dchi < 0.0) or \
                    (chi[i] >= self.chi_max[i] and dchi > 0.0):
                dchi = 0.0
            out[6 + i] = dchi
        dx[:8] = out
        return dx

    def v(self, t: float, x: np.ndarray, u: Inputs) -> np.ndarray:
        """Actuator command: the state v (eq. 13), or the PD torque in ``pd`` mode."""
        if self.mode == "pd":
            return pd_law(u.q - u.yd, u.dq - u.dyd, self.Kp, self.Kd)
        return x[_SL_V].copy()

    def diagnostics(self, t: float, x: np.ndarray, u: Inputs) -> dict[str, Any]:
        """e1, b1, constraint margin min_i (b1 - |e1_i|) / b1, weight norms, a2O, chi."""
        e1 = u.q - u.yd
        return {"e1": e1, "b1": barrier(t, self.p)[0],
                "constraint_margin": constraint_margin(t, e1, self.p),
                "norm_W": float(np.linalg.norm(x[_SL_W])),
                "norm_Wtau": float(np.linalg.norm(x[_SL_WT])),
                "a2O": x[_SL_A2O].copy(), "Lambda_hat": x[_SL_LH].copy(),
                "chi": x[_SL_CHI].copy()}


def constraint_margin(t: float, e1: np.ndarray, p: ControllerParams) -> float:
    """min_i (b1(t) - |e1_i|) / b1(t): 1 on the reference, <= 0 once the barrier is reached."""
    b1 = barrier(t, p)[0]
    return float(np.min((b1 - np.abs(e1)) / b1))
