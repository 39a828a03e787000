"""The slave of a Model Exchange group (:mod:`ftcosim.master.me`): its members' states as
one ODE, solved by one solver (:mod:`ftcosim.master.odesolvers`).

Every right-hand-side evaluation sets the time and the states of every member, then, in
dependency order, sets each member's inputs from the outputs just read (connections inside
the group), from the group's inputs (connections from outside, held over the
communication step) or from signals (functions of time, in a group nothing outside
drives), reads its outputs and its derivatives (the evaluations are written as source
for each group: :mod:`ftcosim.master.mecompile`). Time events (``nextEventTime``), state
events (roots of the event indicators), step events (``completedIntegratorStep``, once per
integration segment) and the event iteration (bounded by :data:`MAX_EVENT_ITERATIONS`)
are handled here; a jump of a group input at a communication point restarts the solver.

Its raw calls (``set_call``, ``get_call``, ``step_call``) are Python callables returning an
FMI-like status (0 OK, 3 failed: :meth:`MeGroup.failure` then gives the reason), so that the
compiled loop, the reference methods and step control run it unchanged.
"""
from __future__ import annotations

import ctypes
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master.me import GroupSpec
from ftcosim.master.mecompile import GroupEvaluations
from ftcosim.master.memembers import member
from ftcosim.master.odesolvers import OdeSolver, SolverFailed, make_solver
from ftcosim.master.slaves import FmiCallFailed, RawCall, Reader, Slave, double_view

__all__ = ["MAX_EVENT_ITERATIONS", "MAX_EVENTS_PER_STEP", "MeGroup"]

MAX_EVENT_ITERATIONS = 100
"""Rounds of newDiscreteStates / updateDiscreteStates before an event iteration that does
not settle is an error."""
MAX_EVENTS_PER_STEP = 1000
"""Events within one communication step before it is an event storm."""

class _GroupError(Exception):
    """A failure of the group itself (event iteration, storm): its one-line reason."""

    def __init__(self, component: str, function: str, status: str):
        self.error = FmiCallFailed(component, function, status, [])
        super().__init__(str(self.error))


@dataclass
class _Saved:
    """One saved communication point of a group (see :meth:`MeGroup.save_state`)."""

    states: list[ctypes.c_void_p] = field(default_factory=list)
    t: float = 0.0
    x: array = field(default_factory=lambda: array("d"))
    next_event: float = math.inf
    ext: array = field(default_factory=lambda: array("d"))


class MeGroup(GroupEvaluations, Slave):
    """Connected Model Exchange components as one slave, integrated by one solver."""

    SET_NAME, GET_NAME, STEP_NAME = "ME inputs", "ME outputs", "ME step"

    def __init__(self, name: str, path: Path, md: ModelDescription):
        super().__init__(name, path, md)
        spec: GroupSpec = md.me_group  # type: ignore[attr-defined]
        self.spec = spec
        self.members = [member(n, p, m) for n, p, m in spec.members]
        self.nx = sum(m.nx for m in self.members)
        self.nz = sum(m.nz for m in self.members)
        self.x = (ctypes.c_double * max(1, self.nx))()
        self.dx = (ctypes.c_double * max(1, self.nx))()
        self.z = (ctypes.c_double * max(1, self.nz))()
        self._time = ctypes.c_double()
        self.t = 0.0
        self.solver: OdeSolver | None = None
        self.next_event = math.inf
        self._error: FmiCallFailed | None = None
        self._nonfinite: str | None = None
        self._jump = False
        self._ext_last = array("d")
        self._saved: dict[int, _Saved] = {}
        self.events = 0
        self.state_names = [
            f"{self.members[i].name}.{(d.variable.derivative or d.variable).name}"
            for i, (_n, _p, mdm) in enumerate(spec.members) for d in mdm.derivatives]

    # ---- set-up --------------------------------------------------------------------------
    @property
    def can_roll_back(self) -> bool:
        return all(m.can_roll_back for m in self.members)

    def instantiate(self, start: float, stop: float) -> None:
        self.t = start
        self._time.value = start
        self._stop_time = stop
        for m in self.members:
            m.instantiate(start, stop)
        x_off = z_off = 0
        self._me: list[dict[str, RawCall]] = []
        for m in self.members:
            self._me.append(m.me_calls(self._time, self.x, self.dx, self.z, x_off, z_off))
            x_off += m.nx
            z_off += m.nz

    def _split(self, vrs: list[int]) -> dict[int, tuple[list[int], list[int]]]:
        """Group value references -> {member: (its value references, positions in vrs)}."""
        out: dict[int, tuple[list[int], list[int]]] = {}
        for p, vr in enumerate(vrs):
            i, var = self.spec.variables[vr]
            refs, pos = out.setdefault(i, ([], []))
            refs.append(var.valueReference)
            pos.append(p)
        return out

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        running = self.solver is not None
        for i, (refs, pos) in self._split(vrs).items():
            member = self.members[i]
            if running:  # a parameter event: set in event mode, then the event iteration
                self._jump = True
                self._event(self.t, before=lambda m=member, r=refs, p=pos: m.set_typed(
                    kind, r, [values[q] for q in p]))
            else:
                member.set_typed(kind, refs, [values[q] for q in pos])

    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        out: list[Reader] = []
        for i, (refs, pos) in self._split(vrs).items():
            for fn, args, name, buf, positions in self.members[i].typed_readers(kind, refs):
                out.append((fn, args, name, buf, [pos[q] for q in positions]))
        return out

    def get_typed(self, kind: str, vrs: list[int]) -> list[Any]:
        if kind != "String":
            return super().get_typed(kind, vrs)
        out: list[Any] = [None] * len(vrs)
        for i, (refs, pos) in self._split(vrs).items():
            for p, value in zip(pos, self.members[i].get_typed(kind, refs)):
                out[p] = value
        return out

    def bind_io(self, in_vrs: list[int], out_vrs: list[int], out_buf: Any = None) -> None:
        """The group's inputs and outputs, and the member routes and evaluations."""
        self.in_buf = (ctypes.c_double * len(in_vrs))()
        self.out_buf = (ctypes.c_double * len(out_vrs))() if out_buf is None else out_buf
        self.in_mv, self.out_mv = double_view(self.in_buf), double_view(self.out_buf)
        n = len(self.members)
        ins: list[list[str]] = [[] for _ in range(n)]
        outs: list[list[str]] = [[] for _ in range(n)]

        def need(table: list[list[str]], i: int, var: str) -> int:
            if var not in table[i]:
                table[i].append(var)
            return table[i].index(var)

        sources: list[list[tuple[int, Any]]] = [[] for _ in range(n)]
        for s, o, d, i_name in self.spec.internal:
            sources[d].append((need(ins, d, i_name), ("int", s, need(outs, s, o))))
        for p, vr in enumerate(in_vrs):
            i, var = self.spec.variables[vr]
            sources[i].append((need(ins, i, var.name), ("ext", p)))
        for j, (i, name, _src) in enumerate(self.spec.signals):
            sources[i].append((need(ins, i, name), ("sig", j)))
        exposed = []
        for p, vr in enumerate(out_vrs):
            i, var = self.spec.variables[vr]
            exposed.append((p, i, need(outs, i, var.name)))
        for i, m in enumerate(self.members):
            vr_of = {v.name: v.valueReference for v in reversed(m.md.modelVariables)}
            m.bind_io([vr_of[v] for v in ins[i]], [vr_of[v] for v in outs[i]])
        self._has_inputs = bool(in_vrs)
        self._ext_last = array("d", self.in_mv)
        self._compile(sources, exposed)
        self.set_call = RawCall(self._set_fn, (), self.SET_NAME)
        self.get_call = RawCall(self._get_fn, (), self.GET_NAME)
        self.step_call = self._step_call()

    def _fail(self, i: int, function: str, status: int) -> int:
        self._error = self.members[i].failure(function, status)
        return -1

    def _nonfinite_derivative(self, t: float) -> int:
        bad = [n for n, v in zip(self.state_names, self.dx) if not math.isfinite(v)]
        names = ", ".join(f"der({b})" for b in bad[:3]) + (" ..." if len(bad) > 3 else "")
        self._nonfinite = f"non-finite derivative {names} at t = {t:.9g} s"
        return 1

    # ---- initialisation ---------------------------------------------------------------
    def enter_initialization(self) -> None:
        for m in self.members:
            m.enter_initialization()

    def exit_initialization(self) -> None:
        for m in self.members:
            m.exit_initialization()
        # Model Exchange FMUs leave initialisation in Event Mode
        self._event(self.t, enter=False)
        s = self.spec.settings
        atol = []
        for m in self.members:
            atol += [s.atol * nominal for nominal in m.nominals(m.nx)]
        if self.nx or self.nz:
            try:
                self.solver = make_solver(s.solver, self.nx, self.nz, self.x, self.dx, self.z,
                                          self._rhs, self._roots, s.rtol, atol, s.max_step)
                self.solver.reset(self.t)
            except SolverFailed as exc:
                raise self._solver_failure(exc) from None
        else:
            self.solver = _NoSolver()
        self._ext_last = array("d", self.in_mv)

    # ---- the hot path -------------------------------------------------------------------
    def _set_fn(self, values: Any = None) -> int:
        if values is not None:
            self.in_buf[:] = list(values)
        if self.solver is not None and self._has_inputs and self._ext_last != array(
                "d", self.in_mv):
            self._jump = True  # held inputs change here: the right-hand side jumps
        st = self._route()
        return 0 if st == 0 else 3

    def _get_fn(self) -> int:
        return self._expose()

    def _step_call(self) -> RawCall:
        return RawCall(self._step_fn, (self.t_arg, self.h_arg), self.STEP_NAME)

    def _step_fn(self, t_arg: Any, h_arg: Any) -> int:
        try:
            self._advance(t_arg.value, t_arg.value + h_arg.value)
        except _GroupError as exc:
            self._error = exc.error
            return 3
        except SolverFailed as exc:
            self._error = self._solver_failure(exc)
            return 3
        except FmiCallFailed as exc:
            self._error = exc
            return 3
        return 0

    def failure(self, function: str, status: int | str) -> FmiCallFailed:
        error, self._error = self._error, None
        return error if error is not None else super().failure(function, status)

    def _solver_failure(self, exc: SolverFailed) -> FmiCallFailed:
        if self._error is not None:  # a member's call failed inside the solver
            error, self._error = self._error, None
            return error
        name = self.solver.name if self.solver is not None else self.spec.settings.solver
        text = f"{exc.flag} at t = {exc.t:.9g} s: {exc.message}"
        who = self.name
        if self._nonfinite:
            text += f"; {self._nonfinite}"
            who = self._nonfinite_member() or who
        return FmiCallFailed(who, name, text, [])

    def _nonfinite_member(self) -> str | None:
        bad = [n for n, v in zip(self.state_names, self.dx) if not math.isfinite(v)]
        return bad[0].split(".", 1)[0] if bad else None

    def _advance(self, t: float, t_end: float) -> None:
        solver = self.solver
        assert solver is not None
        tol = 1e-9 * max(t_end - t, 1e-12)
        self.t = t
        self._time.value = t
        if self._jump:
            self._jump = False
            solver.reset(t)
        self._ext_last = array("d", self.in_mv)
        self._nonfinite = None
        events = 0
        while True:
            te = self.next_event
            timed = te <= t_end + tol
            t_stop = te if timed else t_end
            # never past a time event, nor past the step when held inputs change there
            bound = min(te, t_end) if self._has_inputs else te
            root = False
            if t_stop - self.t > tol:
                root = solver.advance(t_stop, bound)
                self.t = solver.t
            else:
                self.t = max(self.t, t_stop)
            self._check(self._place(self.t))
            step_event = self._completed_step()
            if root or step_event or (timed and self.t >= te - tol):
                events += 1
                if events > MAX_EVENTS_PER_STEP:
                    raise _GroupError(self.name, "event handling", (
                        f"an event storm: more than {MAX_EVENTS_PER_STEP} events between t = "
                        f"{t:.9g} s and t = {self.t:.17g} s (events closer together than "
                        f"{solver.name} can step)"))
                self._event(self.t)
                solver.reset(self.t)
            if self.t >= t_end - tol:
                break
        self.t = t_end

    def _check(self, status: int) -> None:
        if status != 0:
            error, self._error = self._error, None
            if error is None:
                raise _GroupError(self.name, "ME evaluation", f"failed ({status})")
            raise error

    def _completed_step(self) -> bool:
        enter = False
        for m, calls in zip(self.members, self._me):
            if getattr(m.md.modelExchange, "needsCompletedIntegratorStep", True) is False:
                continue
            wants, stop = m.completed(calls["completed"])
            if stop:
                raise _GroupError(m.name, "completedIntegratorStep",
                                  f"terminateSimulation at t = {self.t:.9g} s")
            enter = enter or wants
        return enter

    def _event(self, t: float, enter: bool = True, before: Any = None) -> None:
        """Event iteration of every member at ``t`` (bounded), then Continuous-Time Mode,
        the states read back and the next time event."""
        self._time.value = t
        if enter:
            for m in self.members:
                m.enter_event_mode()
        if before is not None:
            before()
        self._check(self._route())
        next_event = math.inf
        for _round in range(MAX_EVENT_ITERATIONS):
            pending = []
            next_event = math.inf
            for m in self.members:
                needed, stop, _nom, _val, defined, when = m.new_discrete_states()[:6]
                if stop:
                    raise _GroupError(m.name, "event iteration",
                                      f"terminateSimulation at t = {t:.9g} s")
                if needed:
                    pending.append(m.name)
                if defined:
                    next_event = min(next_event, when)
            inputs = [array("d", m.in_mv) for m in self.members if m.in_mv is not None]
            self._check(self._route())
            moved = inputs != [array("d", m.in_mv) for m in self.members if m.in_mv is not None]
            if not pending and not moved:
                break
        else:
            who = pending[0] if pending else self.name
            raise _GroupError(who, f"the event iteration at t = {t:.9g} s", (
                f"no fixed point: discrete states still change after {MAX_EVENT_ITERATIONS} "
                "rounds of newDiscreteStates/updateDiscreteStates"))
        for m in self.members:
            m.enter_continuous_time_mode()
        for m, calls in zip(self.members, self._me):
            if "get_states" in calls:
                fn, args, name = calls["get_states"]
                status = fn(*args)
                if status > 1:
                    raise m.failure(name, status)
        if next_event <= t:
            raise _GroupError(self.name, "event iteration", (
                f"next time event at t = {next_event:.9g} s is not after the event at "
                f"t = {t:.9g} s"))
        self.next_event = next_event
        self.events += 1
        self._check(self._place(t))

    # ---- rollback ---------------------------------------------------------------------------
    def save_state(self, state: ctypes.c_void_p) -> None:
        saved = self._saved.get(id(state))
        if saved is None:
            saved = self._saved[id(state)] = _Saved([ctypes.c_void_p() for _ in self.members])
            state.value = id(saved)  # non-NULL: free_state is called for it
        for m, s in zip(self.members, saved.states):
            m.save_state(s)
        saved.t, saved.x = self.t, array("d", self.x)
        saved.next_event, saved.ext = self.next_event, array("d", self.in_mv)

    def restore_state(self, state: ctypes.c_void_p) -> None:
        saved = self._saved[id(state)]
        for m, s in zip(self.members, saved.states):
            m.restore_state(s)
        self.t, self.next_event = saved.t, saved.next_event
        self.x[:] = saved.x
        self.in_buf[:] = saved.ext
        # CVode's history cannot be copied through its API: it starts again from the
        # restored point (as after an event)
        if self.solver is not None:
            self.solver.reset(self.t)
        self._check(self._place(self.t))

    def free_state(self, state: ctypes.c_void_p) -> None:
        saved = self._saved.pop(id(state), None)
        if saved is not None:
            for m, s in zip(self.members, saved.states):
                m.free_state(s)
        state.value = None

    # ---- the end -------------------------------------------------------------------------------
    me_group_statistics = True

    def statistics(self) -> dict[str, Any]:
        out: dict[str, Any] = {"solver": self.solver.name if self.solver else None,
                               "states": self.nx, "event_indicators": self.nz,
                               "events": self.events}
        if self.solver is not None:
            out.update(self.solver.statistics())
        return out

    def terminate(self) -> None:
        for m in self.members:
            m.terminate()

    def free(self) -> None:
        if self.solver is not None:
            self.solver.free()
        errors = []
        for m in self.members:
            try:
                m.free()
            except Exception as exc:  # noqa: BLE001 - freeing must reach every member
                errors.append(exc)
        if errors:
            raise errors[0]


class _NoSolver(OdeSolver):
    """A group without states or event indicators: time only moves on."""

    name = "no solver (no states)"

    def __init__(self) -> None:
        self.t = 0.0

    def reset(self, t: float) -> None:
        self.t = t

    def advance(self, t_stop: float, bound: float) -> bool:
        self.t = t_stop
        return False

    def statistics(self) -> dict[str, int]:
        return {}
