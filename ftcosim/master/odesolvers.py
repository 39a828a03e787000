"""ODE solvers for the Model Exchange group (:mod:`ftcosim.master.me`): library solvers
behind one small interface.

* :class:`CVodeSolver`: SUNDIALS CVode (BDF with a dense Newton solver, or Adams with a
  fixed-point iteration) through the SUNDIALS libraries fmpy ships, called with ctypes.
  fmpy's own ``fmpy.sundials.CVodeSolver`` is BDF only, takes no absolute tolerance and
  raises a bare Exception; the functions are bound here on the same libraries
  (``lib["name"]`` makes a new function object, so fmpy's bindings keep their argtypes).
* :class:`ScipySolver`: ``scipy.integrate.solve_ivp`` (RK45, RK23, DOP853, Radau, BDF,
  LSODA), one call per integration segment, event indicators as terminal events.

The problem is given as two functions on the group's own buffers: ``rhs(t)`` reads the
states from ``x`` and writes the derivatives into ``dx``; ``roots(t)`` reads ``x`` and
writes the event indicators into ``z``; both return 0 (ok), 1 (recoverable: a
non-finite value, try a smaller step) or -1 (failed: the group holds the reason).
"""
from __future__ import annotations

import ctypes
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

__all__ = ["CVodeSolver", "OdeSolver", "ScipySolver", "SolverFailed", "make_solver"]

Problem = Callable[[float], int]


class SolverFailed(Exception):
    """The solver could not go on; ``flag`` is its name of the failure, ``message`` its text."""

    def __init__(self, flag: str, message: str, t: float):
        self.flag, self.message, self.t = flag, message, t
        super().__init__(f"{flag} at t = {t:.9g} s: {message}")


class OdeSolver(ABC):
    """Integrates x' = f(t, x) with root finding on the event indicators."""

    name = ""

    def __init__(self, nx: int, nz: int, x: Any, dx: Any, z: Any, rhs: Problem,
                 roots: Problem, rtol: float, atol: list[float], max_step: float):
        self.nx, self.nz = nx, nz
        self.x, self.dx, self.z = x, dx, z
        """ctypes double arrays of the group: states, derivatives, event indicators."""
        self.rhs, self.roots = rhs, roots
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.t = 0.0

    @abstractmethod
    def reset(self, t: float) -> None:
        """Start again from ``t`` and the states in ``x`` (after an event, an input jump or
        a rollback): the solver keeps no history across a discontinuity."""

    @abstractmethod
    def advance(self, t_stop: float, bound: float) -> bool:
        """Integrate to ``t_stop`` or to the first root before it; ``x`` then holds the
        states at ``self.t``. Returns True when a root stopped it. ``bound`` (>= t_stop):
        never step past it (a time event, or a held input that changes there); up to it
        the solver may step past ``t_stop`` and interpolate. Raises :class:`SolverFailed`."""

    @abstractmethod
    def statistics(self) -> dict[str, int]:
        """Solver counters (steps, right-hand-side evaluations, ...)."""

    def free(self) -> None:  # noqa: B027 - solvers without C memory have nothing to free
        """Release the solver's memory."""


def make_solver(kind: str, *args: Any) -> OdeSolver:
    """The solver ``kind`` (``cvode-bdf``, ``cvode-adams``, or a solve_ivp method)."""
    if kind.startswith("cvode-"):
        return CVodeSolver(kind.removeprefix("cvode-"), *args)
    return ScipySolver(kind, *args)


# ---- SUNDIALS CVode --------------------------------------------------------------------------
_CV_SUCCESS, _CV_TSTOP_RETURN, _CV_ROOT_RETURN = 0, 1, 2
_CV_ADAMS, _CV_BDF, _CV_NORMAL = 1, 2, 1
_MAX_NUM_STEPS = 100_000
"""Internal steps per call before CV_TOO_MUCH_WORK (fmpy's default, 500, stops a long
communication step of a stiff model that CVode would finish)."""

_RHS = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p,
                        ctypes.c_void_p)
_ROOT = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p,
                         ctypes.c_void_p)
_ERR = ctypes.CFUNCTYPE(None, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p,
                        ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
_API: dict[str, Any] = {}


def _api() -> dict[str, Any]:
    """The SUNDIALS functions used here, bound once per process on fmpy's libraries."""
    if _API:
        return _API
    from fmpy.sundials import libraries as lib

    P, I, D, L = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_long  # noqa: N806
    table = {
        (lib.sundials_core, "SUNContext_Create"): (I, [I, P]),
        (lib.sundials_core, "SUNContext_Free"): (I, [P]),
        (lib.sundials_core, "SUNContext_ClearErrHandlers"): (I, [P]),
        (lib.sundials_core, "SUNContext_PushErrHandler"): (I, [P, _ERR, P]),
        (lib.sundials_core, "N_VGetArrayPointer"): (P, [P]),
        (lib.sundials_nvecserial, "N_VNew_Serial"): (P, [ctypes.c_int64, P]),
        (lib.sundials_nvecserial, "N_VDestroy_Serial"): (None, [P]),
        (lib.sundials_sunmatrixdense, "SUNDenseMatrix"): (P, [ctypes.c_int64, ctypes.c_int64,
                                                              P]),
        (lib.sundials_core, "SUNMatDestroy"): (None, [P]),
        (lib.sundials_sunlinsoldense, "SUNLinSol_Dense"): (P, [P, P, P]),
        (lib.sundials_core, "SUNLinSolFree"): (I, [P]),
        (lib.sundials_cvode, "SUNNonlinSol_FixedPoint"): (P, [P, I, P]),
        (lib.sundials_cvode, "SUNNonlinSolFree_FixedPoint"): (I, [P]),
        (lib.sundials_cvode, "CVodeCreate"): (P, [I, P]),
        (lib.sundials_cvode, "CVodeInit"): (I, [P, _RHS, D, P]),
        (lib.sundials_cvode, "CVodeReInit"): (I, [P, D, P]),
        (lib.sundials_cvode, "CVodeSVtolerances"): (I, [P, D, P]),
        (lib.sundials_cvode, "CVodeRootInit"): (I, [P, I, _ROOT]),
        (lib.sundials_cvode, "CVodeSetLinearSolver"): (I, [P, P, P]),
        (lib.sundials_cvode, "CVodeSetNonlinearSolver"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeSetMaxStep"): (I, [P, D]),
        (lib.sundials_cvode, "CVodeSetMaxNumSteps"): (I, [P, L]),
        (lib.sundials_cvode, "CVodeSetStopTime"): (I, [P, D]),
        (lib.sundials_cvode, "CVodeClearStopTime"): (I, [P]),
        (lib.sundials_cvode, "CVodeSetNoInactiveRootWarn"): (I, [P]),
        (lib.sundials_cvode, "CVodeSetMaxHnilWarns"): (I, [P, I]),
        (lib.sundials_cvode, "CVode"): (I, [P, D, P, P, I]),
        (lib.sundials_cvode, "CVodeGetRootInfo"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeGetReturnFlagName"): (ctypes.c_char_p, [L]),
        (lib.sundials_cvode, "CVodeGetNumSteps"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeGetNumRhsEvals"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeGetNumLinRhsEvals"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeGetNumGEvals"): (I, [P, P]),
        (lib.sundials_cvode, "CVodeFree"): (None, [P]),
    }
    out = {}
    for (dll, name), (restype, argtypes) in table.items():
        try:
            fn = dll[name]
        except AttributeError:  # an older SUNDIALS without it (CVodeClearStopTime: < 6.5)
            continue
        fn.restype, fn.argtypes = restype, argtypes
        out[name] = fn
    _API.update(out)
    return _API


class CVodeSolver(OdeSolver):
    """SUNDIALS CVode: ``bdf`` (dense Newton, Jacobian by difference quotients) or
    ``adams`` (fixed-point iteration, no Jacobian)."""

    def __init__(self, method: str, *args: Any):
        super().__init__(*args)
        self.name = f"CVode {method.upper()}"
        api = self._api = _api()
        self._mem: Any = None
        self._final: dict[str, int] = {}
        self._done: dict[str, int] = {}
        self._n = max(1, self.nx)  # CVode needs a state: a model without one gets x' = 0
        self._error = ""
        self._ctx = ctypes.c_void_p()
        self._check(api["SUNContext_Create"](0, ctypes.byref(self._ctx)), "SUNContext_Create")
        # The default handler prints to stderr; the message goes into the error instead.
        api["SUNContext_ClearErrHandlers"](self._ctx)
        self._err_fn = _ERR(self._on_error)
        api["SUNContext_PushErrHandler"](self._ctx, self._err_fn, None)
        self._y = api["N_VNew_Serial"](self._n, self._ctx)
        self._tol = api["N_VNew_Serial"](self._n, self._ctx)
        self._ydata = api["N_VGetArrayPointer"](self._y)
        tol = (ctypes.c_double * self._n).from_address(api["N_VGetArrayPointer"](self._tol))
        tol[:] = list(self.atol) if self.nx else [1.0]
        self._nbytes = 8 * self.nx
        self._data: dict[int, int] = {}
        """N_Vector address -> its data address (CVode passes a few vectors, again and
        again: one C call saved per evaluation)."""
        self._rhs_fn, self._root_fn = _RHS(self._f), _ROOT(self._g)
        self._mem = api["CVodeCreate"](_CV_ADAMS if method == "adams" else _CV_BDF, self._ctx)
        self._A = self._LS = self._NLS = None
        self._write_y()
        self._check(api["CVodeInit"](self._mem, self._rhs_fn, 0.0, self._y), "CVodeInit")
        self._check(api["CVodeSVtolerances"](self._mem, self.rtol, self._tol),
                    "CVodeSVtolerances")
        if self.nz:
            self._check(api["CVodeRootInit"](self._mem, self.nz, self._root_fn),
                        "CVodeRootInit")
            api["CVodeSetNoInactiveRootWarn"](self._mem)
        if method == "adams":
            self._NLS = api["SUNNonlinSol_FixedPoint"](self._y, 0, self._ctx)
            self._check(api["CVodeSetNonlinearSolver"](self._mem, self._NLS),
                        "CVodeSetNonlinearSolver")
        else:
            self._A = api["SUNDenseMatrix"](self._n, self._n, self._ctx)
            self._LS = api["SUNLinSol_Dense"](self._y, self._A, self._ctx)
            self._check(api["CVodeSetLinearSolver"](self._mem, self._LS, self._A),
                        "CVodeSetLinearSolver")
        if math.isfinite(self.max_step):
            self._check(api["CVodeSetMaxStep"](self._mem, self.max_step), "CVodeSetMaxStep")
        api["CVodeSetMaxNumSteps"](self._mem, _MAX_NUM_STEPS)
        # no "t + h = t" warnings on stdout (near a singularity: the error that follows says it)
        api["CVodeSetMaxHnilWarns"](self._mem, -1)
        self._tret = ctypes.c_double()
        self._roots = (ctypes.c_int * max(1, self.nz))()
        self._stop_set = False

    def _on_error(self, line: int, func: bytes, file: bytes, msg: bytes, code: int,
                  user: Any, ctx: Any) -> None:
        self._error = (msg or b"").decode("utf-8", "replace").strip()

    def _check(self, flag: int, function: str) -> None:
        if flag < 0:
            raise SolverFailed(function, self._error or f"returned {flag}", self.t)

    def _addr(self, vec: int) -> int:
        addr = self._data.get(vec)
        if addr is None:
            addr = self._data[vec] = self._api["N_VGetArrayPointer"](vec)
        return addr

    def _f(self, t: float, y: int, ydot: int, user: Any) -> int:
        if not self.nx:
            ctypes.memset(self._addr(ydot), 0, 8)
            return 0
        ctypes.memmove(self.x, self._addr(y), self._nbytes)
        status = self.rhs(t)
        ctypes.memmove(self._addr(ydot), self.dx, self._nbytes)
        return status

    def _g(self, t: float, y: int, gout: int, user: Any) -> int:
        if self.nx:
            ctypes.memmove(self.x, self._addr(y), self._nbytes)
        status = self.roots(t)
        ctypes.memmove(gout, self.z, 8 * self.nz)
        return status

    def _write_y(self) -> None:
        if self.nx:
            ctypes.memmove(self._ydata, self.x, self._nbytes)
        else:
            ctypes.memset(self._ydata, 0, 8)

    def reset(self, t: float) -> None:
        self.t = t
        self._write_y()
        # CVodeReInit zeroes CVode's counters: what they held so far is kept here
        for key, value in self._counters().items():
            self._done[key] = self._done.get(key, 0) + value
        self._check(self._api["CVodeReInit"](self._mem, t, self._y), "CVodeReInit")
        self._stop_set = False

    def advance(self, t_stop: float, bound: float) -> bool:
        api = self._api
        if math.isfinite(bound):
            self._check(api["CVodeSetStopTime"](self._mem, bound), "CVodeSetStopTime")
            self._stop_set = True
        elif self._stop_set and "CVodeClearStopTime" in api:
            api["CVodeClearStopTime"](self._mem)
            self._stop_set = False
        self._error = ""
        flag = api["CVode"](self._mem, t_stop, self._y, ctypes.byref(self._tret), _CV_NORMAL)
        if flag < 0:
            name = (api["CVodeGetReturnFlagName"](flag) or b"").decode()
            raise SolverFailed(f"{name} ({flag})", self._error or "no message", self._tret.value)
        if flag == _CV_TSTOP_RETURN:
            self._stop_set = False  # CVode disables a stop time once it has returned there
        self.t = self._tret.value if flag == _CV_ROOT_RETURN else t_stop
        if self.nx:
            ctypes.memmove(self.x, self._ydata, self._nbytes)
        return flag == _CV_ROOT_RETURN

    def statistics(self) -> dict[str, int]:
        if not self._mem:
            return dict(self._final)
        return {k: v + self._done.get(k, 0) for k, v in self._counters().items()}

    def _counters(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for key, name in (("steps", "CVodeGetNumSteps"), ("rhs_evaluations", "CVodeGetNumRhsEvals"),
                          ("jacobian_rhs_evaluations", "CVodeGetNumLinRhsEvals"),
                          ("root_evaluations", "CVodeGetNumGEvals")):
            if key == "jacobian_rhs_evaluations" and self._LS is None:
                continue
            value = ctypes.c_long()
            self._api[name](self._mem, ctypes.byref(value))
            out[key] = value.value
        return out

    def free(self) -> None:
        api = self._api
        if self._mem:
            self._final = self.statistics()
            api["CVodeFree"](ctypes.byref(ctypes.c_void_p(self._mem)))
            self._mem = None
            if self._LS:
                api["SUNLinSolFree"](self._LS)
            if self._A:
                api["SUNMatDestroy"](self._A)
            if self._NLS:
                api["SUNNonlinSolFree_FixedPoint"](self._NLS)
            api["N_VDestroy_Serial"](self._y)
            api["N_VDestroy_Serial"](self._tol)
            api["SUNContext_Free"](ctypes.byref(self._ctx))

    def __del__(self) -> None:
        self.free()


# ---- scipy solve_ivp --------------------------------------------------------------------------
class ScipySolver(OdeSolver):
    """``scipy.integrate.solve_ivp`` with ``method``; one call per integration segment (a
    restart at every communication point: solve_ivp keeps nothing between calls)."""

    def __init__(self, method: str, *args: Any):
        super().__init__(*args)
        import numpy as np

        self.name = f"scipy {method}"
        self.method = method
        self._np = np
        self._xv = np.ctypeslib.as_array(self.x) if self.nx else np.zeros(1)
        self._dxv = np.ctypeslib.as_array(self.dx) if self.nx else np.zeros(1)
        self._zv = np.ctypeslib.as_array(self.z) if self.nz else np.zeros(0)
        self._state = np.array(self._xv[:self.nx], dtype=float) if self.nx else np.zeros(1)
        self._z_at: tuple[float, bytes] | None = None
        self._stats = {"calls": 0, "rhs_evaluations": 0, "root_evaluations": 0}
        self._failure: str | None = None

    def reset(self, t: float) -> None:
        self.t = t
        self._state = self._np.array(self._xv[:self.nx], dtype=float) if self.nx \
            else self._np.zeros(1)

    def _fun(self, t: float, y: Any) -> Any:
        self._stats["rhs_evaluations"] += 1
        if not self.nx:
            return self._np.zeros(1)
        self._xv[:] = y
        status = self.rhs(t)
        if status != 0:  # failed, or a non-finite derivative (which would loop solve_ivp's
            raise _Abort  # step control forever: NaN compares false): stop here
        return self._dxv.copy()

    def _indicator(self, i: int) -> Callable[[float, Any], float]:
        def g(t: float, y: Any) -> float:
            key = (t, y.tobytes())
            if self._z_at != key:  # solve_ivp asks each event function at the same point
                self._stats["root_evaluations"] += 1
                if self.nx:
                    self._xv[:] = y
                if self.roots(t) < 0:
                    raise _Abort
                self._z_at = key
            return float(self._zv[i])
        g.terminal = True  # type: ignore[attr-defined]
        return g

    def advance(self, t_stop: float, bound: float) -> bool:
        from scipy.integrate import solve_ivp

        events = []
        if self.nz:
            if self.nx:
                self._xv[:] = self._state
            if self.roots(self.t) < 0:
                raise SolverFailed("event indicators", "failed", self.t)
            # an indicator at 0 where the segment starts (just after its event) would stop
            # the segment at once: only sign changes away from 0 are roots
            events = [self._indicator(i) for i in range(self.nz) if self._zv[i] != 0.0]
        self._stats["calls"] += 1
        kwargs: dict[str, Any] = {"rtol": self.rtol, "atol": self.atol if self.nx else 1.0}
        if math.isfinite(self.max_step):
            kwargs["max_step"] = self.max_step
        before = self._zv.copy()
        watched = [i for i in range(self.nz) if self._zv[i] != 0.0]
        try:
            sol = solve_ivp(self._fun, (self.t, t_stop), self._state, method=self.method,
                            events=events or None, dense_output=bool(events), **kwargs)
            if sol.status < 0:
                raise SolverFailed("solve_ivp", sol.message, float(sol.t[-1]))
            root = sol.status == 1
            if root:
                t_ev = min(float(te[0]) for te in sol.t_events if len(te))
                hit = next(k for k, te in enumerate(sol.t_events) if len(te) and te[0] == t_ev)
                self.t, self._state = self._past_root(sol.sol, t_ev, watched[hit],
                                                      before[watched[hit]])
        except _Abort:
            raise SolverFailed("solve_ivp", "the right-hand side failed", self.t) from None
        if not root:
            self.t, self._state = t_stop, self._np.array(sol.y[:, -1])
        if self.nx:
            self._xv[:] = self._state
        return root

    def _past_root(self, dense: Any, t_ev: float, i: int, z0: float) -> tuple[float, Any]:
        """The first point after the located root where indicator ``i`` has left the sign
        ``z0`` it had (brentq's root may lie on either side; the FMU decides its event by
        the sign, as CVode returns it)."""
        delta = 1e-15 * max(1.0, abs(t_ev))
        for _ in range(64):
            t = t_ev + delta
            y = self._np.array(dense(t))
            if self.nx:
                self._xv[:] = y
            if self.roots(t) < 0:
                raise _Abort
            if self._zv[i] * z0 <= 0.0:
                return t, y
            delta *= 4.0
        return t_ev, self._np.array(dense(t_ev))

    def statistics(self) -> dict[str, int]:
        return dict(self._stats)


class _Abort(Exception):
    """The group's right-hand side failed: stop solve_ivp (the group holds the reason)."""
