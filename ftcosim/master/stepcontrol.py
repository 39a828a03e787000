"""Error-controlled co-simulation: input extrapolation, adaptive steps with rollback, rates.

:class:`ControlledStepper` runs a scenario that asks for any of these
(``[experiment] extrapolation``, ``step_control = "adaptive"``, a component ``period`` or
``extrapolation``; :func:`needs_control`); every other scenario keeps the compiled
fixed-step loop of :mod:`ftcosim.master.loopgen`. It is the third executor of the step
plans of :mod:`ftcosim.master.plan`: it interprets the plan of the scenario's algorithm
with the reference methods of :class:`~ftcosim.master.stepper.Stepper` (``set_inputs``,
``get_outputs``, ``propagate``, ``tune``), each operation given a step-control meaning
(a component not due at this point skips it, a lagging input is extrapolated before it is
set, a slower component's outputs are held until the grid reaches them), so with
extrapolation order 0, no periods and fixed steps it makes exactly the FMI calls the
fixed-step loop makes.

Time is an integer grid: ``t_n = t0 + n h_min`` (``h_min`` = ``min_step`` when adaptive,
else ``step``); a macro step goes from ``n`` to ``n + m`` with the integer ``m`` the
step-size rule picks, cut short to end on an event time or the stop time, so no time is
ever a running sum and event times on the grid are hit exactly. The semantics (who sees
what, the error estimate, the step-size rule) are in docs/scenarios.md, "Step control,
extrapolation and rates".
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any, NamedTuple

from ftcosim.master.errors import ScenarioError
from ftcosim.master.events import to_index
from ftcosim.master.extrapolation import History
from ftcosim.master.interrupts import StopFlag
from ftcosim.master.plan import Record
from ftcosim.master.rates import Rates
from ftcosim.master.rollback import Snapshot, can_roll_back
from ftcosim.master.sampling import Recorder
from ftcosim.master.signals import Ramp, Step
from ftcosim.master.specs import Scenario
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import Node, NonFinite, System
from ftcosim.master.wiring import Wiring

__all__ = ["ControlledStepper", "check_step_control", "needs_control"]

log = logging.getLogger("ftcosim")

#: The step-size rule (docs/scenarios.md): the next length is
#: ``m * clip(SAFETY * err ** (-1 / (order + 1)), FAC_MIN, FAC_MAX)`` grid units, rounded
#: down (at least one unit more when it grows). ``err`` is the step's error relative to
#: the tolerance, ``order`` the lowest extrapolation order in use: the extrapolation error
#: of order p grows like h^(p+1).
SAFETY, FAC_MIN, FAC_MAX = 0.8, 0.25, 1.5
#: After a rejection the step does not grow for this many accepted steps: near a stability
#: limit of the coupling a larger step passes a few times before its error shows, so a
#: size that was just rejected is not tried again at once (each rejection costs a doStep
#: of every FMU).
HOLD = 32


def needs_control(scenario: Scenario) -> bool:
    """The scenario asks for extrapolation, adaptive steps or component periods."""
    exp = scenario.experiment
    return (exp.step_control != "fixed" or exp.extrapolation != 0
            or any(c.period is not None or c.extrapolation
                   for c in scenario.components.values()))


def _element_of(var: str, key: str) -> bool:
    return var == key or (var.startswith(key + "[") and var.endswith("]"))


def check_step_control(wiring: Wiring) -> None:
    """Component ``extrapolation`` names must be inputs driven by a connection."""
    scenario = wiring.scenario
    connected: dict[str, list[str]] = {}
    for _src, dst in wiring.connections:
        connected.setdefault(dst.component, []).append(dst.var.name)
    problems = []
    for name, spec in scenario.components.items():
        for key in spec.extrapolation:
            names = connected.get(name, [])
            if not any(_element_of(v, key) for v in names):
                problems.append(
                    f"{scenario.label}: [components.{name}] extrapolation.{key}: "
                    f"'{name}.{key}' is not an input driven by a connection (connected "
                    f"inputs: {', '.join(names) or 'none'})")
    if problems:
        raise ScenarioError(problems)


class _Link:
    """One connection-driven input: ``dst.in_raw[di]`` from ``src``'s output ``si``."""

    __slots__ = ("dst", "di", "src", "si", "order")

    def __init__(self, dst: Node, di: int, src: Node, si: int, order: int):
        self.dst, self.di, self.src, self.si, self.order = dst, di, src, si, order


class _Kept(NamedTuple):
    """The bookkeeping a rejected step restores (the FMUs' states are in the snapshot)."""

    published: dict[str, int]
    at: dict[str, int]
    history: dict[str, list[tuple[int, tuple[float, ...]]]]


class ControlledStepper(Stepper):
    """Fixed or adaptive macro steps on the integer grid, with extrapolated inputs."""

    def __init__(self, system: System, recorder: Recorder | None = None,
                 progress: Callable[[int, int], None] | None = None, *,
                 compiled: bool = True, stop: StopFlag | None = None):
        exp = system.wiring.scenario.experiment
        adaptive = exp.step_control == "adaptive"
        unit = exp.min_step if adaptive else exp.step
        # Stepper.time, set_inputs (signals) and the events all work on this grid
        super().__init__(system, recorder, progress, compiled=compiled, stop=stop,
                         unit=unit)
        check_step_control(system.wiring)
        self.mode = exp.step_control
        self.unit = unit
        """The grid unit h_min [s]: every time is t0 + n * unit."""
        self.ratio = int(round(exp.step / self.unit))
        """The initial (and, without adaptation, every) step in grid units."""
        self.m_max = int(round(exp.max_step / self.unit)) if adaptive else self.ratio
        self.n_end = self.n_steps
        self.atol, self.rtol = exp.atol, exp.rtol
        self.rates = Rates(system, exp.step)
        self._scale_events(self.ratio)
        self.param_bounds = set().union(*(pe.boundaries() for pe in system.param_events))
        self.breaks = self._breakpoints(exp.event_times)
        self.links: dict[str, list[_Link]] = {}
        self.history: dict[str, History] = {}
        self._build_links()
        names = [n.name for n in system.nodes]
        self._by_name = {n.name: n for n in system.nodes}
        self.published = dict.fromkeys(names, 0)
        """Grid index of each node's last published outputs."""
        self.at = dict.fromkeys(names, 0)
        """Grid index each node's FMU has reached."""
        self.predictions: list[tuple[Node, int, float, int]] = []
        self.snapshot: Snapshot | None = None
        self.fallback: str | None = None
        self.accepted = self.rejected = self.do_steps = self.above_tolerance = 0
        self.step_counts: dict[int, int] = {}
        self._hold = 0
        self.n = self.m = 0
        """The macro step being taken: from grid index ``n`` over ``m`` units."""
        self.due: dict[str, int] = {}
        """Nodes that step in this macro step: their doStep length in grid units."""
        self.fresh: set[str] = set()
        """Nodes whose outputs at the step's end become current in this step."""

    # ---- setup -----------------------------------------------------------------------
    def _scale_events(self, ratio: int) -> None:
        """Event indices from the ``step`` grid to the ``unit`` grid (same times)."""
        if ratio == 1:
            return

        for node in self.system.nodes:
            node.in_events = [e.regridded(ratio) for e in node.in_events]
            node.out_events = [e.regridded(ratio) for e in node.out_events]
        for pe in self.system.param_events:
            pe.events = [e.regridded(ratio) for e in pe.events]

    def _breakpoints(self, event_times: tuple[float, ...]) -> list[int]:
        """Grid indices a step must end on: events, signal steps and ramp ends, event
        times, the stop time."""
        idx = set(self.param_bounds)
        for node in self.system.nodes:
            for e in (*node.in_events, *node.out_events):
                idx.update((e.j_start, e.j_stop))
            for _pos, source in node.signals:
                if isinstance(source, Step):
                    idx.add(to_index(source.time, self.t0, self.unit))
                elif isinstance(source, Ramp):
                    idx.update(to_index(t, self.t0, self.unit) for t in (source.start,
                                                                          source.stop))
        idx.update(to_index(t, self.t0, self.unit) for t in event_times)
        return sorted(j for j in idx if 0 < j < self.n_end) + [self.n_end]

    def _build_links(self) -> None:
        exp = self.system.wiring.scenario.experiment
        comps = self.system.wiring.scenario.components
        for src in self.system.nodes:
            for dst, pairs in src.routes:
                overrides = comps[dst.name].extrapolation
                for si, di in pairs:
                    var = dst.in_names[di]
                    order = next((o for k, o in overrides.items() if _element_of(var, k)),
                                 exp.extrapolation)
                    self.links.setdefault(dst.name, []).append(_Link(dst, di, src, si, order))
                self.history.setdefault(src.name, History())

    # ---- the reference methods, on this grid -----------------------------------------
    def sync_inputs(self, node: Node, j: int) -> None:
        # The recorder passes its own row count for an adaptive run: the grid index is k.
        self.set_inputs(node, self.k)

    def initialise(self) -> None:
        super().initialise()
        for name in self.history:
            self._push(name, 0)

    def _push(self, name: str, j: int) -> None:
        out = self._by_name[name].slave.out_mv
        self.history[name].push(j, tuple(out) if out is not None else ())

    def _publish(self, node: Node, j: int) -> None:
        self.published[node.name] = j
        if node.name in self.history:
            self._push(node.name, j)

    def _do_step(self, node: Node, n: int, length: int) -> None:
        self.do_steps += 1
        node.slave.do_step(self.t0 + n * self.unit, length * self.unit)
        self.at[node.name] = n + length

    def _extrapolate(self, node: Node, n: int, length: int) -> None:
        """Set the lagging inputs of ``node`` for its step ``[n, n + length]``."""
        links = self.links.get(node.name)
        if not links:
            return
        end = n + length
        raw = node.in_raw
        coeffs: dict[tuple[str, int], Any] = {}
        for ln in links:
            src = ln.src
            if self.published[src.name] >= end:
                continue  # the producer's value at the step's end is known: no guess
            hist = self.history[src.name]
            order = min(ln.order, len(hist.points) - 1)
            if order == 0:
                self.predictions.append((src, ln.si, hist.points[-1][1][ln.si], 0))
                continue
            key = (src.name, order)
            c = coeffs.get(key)
            if c is None:
                c = coeffs[key] = hist.coefficients(order, n, length)
            values, w_avg, w_end = c
            si = ln.si
            avg = 0.0
            pred = 0.0
            for v, wa, we in zip(values, w_avg, w_end):
                avg += wa * v[si]
                pred += we * v[si]
            if avg - avg != 0.0:  # an overflowing polynomial: no Inf reaches an FMU
                raise NonFinite(src, [f"{src.out_names[si]} (extrapolated, order {order})"])
            if raw[ln.di] != avg:
                raw[ln.di] = avg
                node.in_dirty = True
            self.predictions.append((src, si, pred, order))

    # ---- one macro step: the plan, under step control -------------------------------
    def macro_step(self, n: int, m: int) -> None:
        """The plan's operations for the macro step ``[n, n + m]`` (``Record`` aside: an
        accepted step is recorded by :meth:`accept_step`)."""
        j = n + m
        self.n, self.m = n, m
        self.due.clear()
        self.fresh.clear()
        for node in self.system.nodes:
            node.stepped = False
            name = node.name
            if self.at[name] == n:
                length = self.due[name] = self.rates.length(node, m)
                if n + length == j:
                    self.fresh.add(name)
            elif self.at[name] == j:  # a slower component's outputs reach this point
                self.fresh.add(name)
        for handler, node in self.program():
            handler(node, n)

    def handlers(self) -> dict[Any, Callable[[Node, int], None]]:
        table = super().handlers()
        table[Record] = self.do_nothing
        return table

    def do_nothing(self, node: Node | None, n: int) -> None:
        """Record: an accepted step is recorded by :meth:`accept_step`."""

    def do_set_start(self, node: Node, n: int) -> None:
        length = self.due.get(node.name)
        if length is None:
            return
        self._extrapolate(node, n, length)
        if node.in_dirty or node.always_set:
            self.set_inputs(node, n)

    def do_do_step(self, node: Node, n: int) -> None:
        length = self.due.get(node.name)
        if length is not None:
            self._do_step(node, n, length)

    def do_set_end(self, node: Node, n: int) -> None:
        if node.name in self.due and node.name in self.fresh:
            self.set_inputs(node, n + self.m)  # its outputs at t_j see the signals at t_j

    def do_get(self, node: Node, n: int) -> None:
        name = node.name
        if name in self.due:
            if name in self.fresh:
                self.get_outputs(node, n + self.m)
            else:  # a slower component: its outputs wait for the grid to reach them
                end = n + self.due[name]
                self.rates.hold_outputs(node, lambda: self.get_outputs(node, end))
        elif name in self.fresh:
            self.rates.publish(node)

    def do_publish(self, node: Node, n: int) -> None:
        if node.name in self.fresh:
            node.stepped = True
            self._publish(node, n + self.m)

    def do_propagate(self, node: Node, n: int) -> None:
        if node.name in self.fresh:
            self.propagate(node, n + self.m)

    def error(self) -> tuple[float, int]:
        """(weighted max error, lowest extrapolation order) of this step's predictions.

        Each prediction of a lagging input is compared with its producer's output at the
        step's end: ``|predicted - actual| / (atol + rtol |actual|)``.
        """
        err, order = 0.0, 2
        for src, si, pred, o in self.predictions:
            y = src.slave.out_mv[si]
            e = abs(pred - y) / (self.atol + self.rtol * abs(y))
            if not e <= err:
                err = e if e == e else math.inf
            order = min(order, o)
        return err, order

    # ---- the step loop ---------------------------------------------------------------
    def propose(self, n: int, m: int) -> int:
        """Length of the next attempt from ``n``: ``m``, cut to end on a breakpoint."""
        nb = self.breaks[_bisect(self.breaks, n)]
        return min(m, nb - n)

    def judge(self, n: int, length: int, err: float) -> bool:
        """Accept the step just taken (overridden by tests to force a rejection)."""
        return err <= 1.0 or length == 1

    def factor(self, err: float, order: int) -> float:
        if not err > 0.0:
            return FAC_MAX if err == 0.0 else FAC_MIN  # NaN: as an overflow
        return min(FAC_MAX, max(FAC_MIN, SAFETY * err ** (-1.0 / (order + 1))))

    def grow(self, m: int, length: int, err: float, order: int) -> int:
        """The next nominal length after an accepted step of ``length`` (nominal ``m``)."""
        if self._hold > 0:
            self._hold -= 1
            return min(m, length) if length == m else m
        if length < m and err <= 1.0:
            return m  # cut short at a breakpoint: keep the nominal length
        fac = self.factor(err, order)
        new = int(length * fac)
        if fac > 1.0:
            new = max(new, length + 1)
        return max(1, min(self.m_max, new))

    def shrink(self, length: int, err: float, order: int) -> int:
        """The length of the retry after a rejected step of ``length``."""
        self._hold = HOLD
        fac = self.factor(err, order) if math.isfinite(err) else FAC_MIN
        return max(1, min(length - 1, int(length * min(fac, SAFETY))))

    def advance(self) -> None:
        exp = self.system.wiring.scenario.experiment
        if self.mode == "adaptive":
            stuck = [n for n in self.system.nodes if not can_roll_back(n)]
            if stuck:
                which = ", ".join(f"'{n.name}' ({n.slave.path.name})" for n in stuck)
                self.fallback = (f"{self.system.wiring.scenario.label}: step_control = "
                                 f"\"adaptive\" needs FMU state get/set, which {which} "
                                 f"cannot do: running fixed steps of h = {exp.step:g} s")
                log.warning("%s", self.fallback)
                self.system.wiring.warnings.append(self.fallback)
                self.mode = "fixed"
            else:
                self.snapshot = Snapshot(self.system)
        if self.pacer is not None:
            self.pacer.start(self.time(self.k))
        try:
            self._loop()
        finally:
            if self.snapshot is not None:
                self.snapshot.free()

    def _loop(self) -> None:
        step = self.macro_step
        snap = self.snapshot
        n, m = self.k, self.ratio
        while n < self.n_end:
            length = self.propose(n, m)
            if snap is not None:
                snap.save()
                kept = _Kept(dict(self.published), dict(self.at),
                             {k: list(h.points) for k, h in self.history.items()})
            self.predictions.clear()
            if n in self.param_bounds or n == 0:
                self.tune(n)
            try:
                step(n, length)
                err, order = self.error() if snap is not None else (0.0, 2)
            except NonFinite:
                if snap is None or length == 1:
                    raise
                err, order = math.inf, 0
            if snap is not None and not self.judge(n, length, err):
                snap.restore()
                self.published, self.at = dict(kept.published), dict(kept.at)
                for k, points in kept.history.items():
                    self.history[k].points.clear()
                    self.history[k].points.extend(points)
                self.rejected += 1
                m = self.shrink(length, err, order)
                continue
            if err > 1.0:
                self.above_tolerance += 1
            self.accept_step(n, length)
            n += length
            if snap is not None:
                m = self.grow(m, length, err, order)

    def accept_step(self, n: int, length: int) -> None:
        """Step ``[n, n + length]`` is accepted: its point becomes the current one."""
        j = n + length
        for name, hist in self.history.items():
            if self.published[name] == j:
                self._push(name, j)  # the values after every feedthrough refresh
                if j in self.breaks:
                    hist.restart()  # a discontinuity may follow: extrapolate afresh
        self.k = j
        self.accepted += 1
        self.step_counts[length] = self.step_counts.get(length, 0) + 1
        fixed_grid = self.ratio == 1 and self.mode == "fixed"
        self.recorder.sample(j if fixed_grid else self.accepted, self.time(j),
                             final=j == self.n_end)
        if self.pacer is not None:
            self.pacer.wait(self.time(j))
        if self.progress is not None and self.accepted % 100 == 0:
            self.progress(j, self.n_end)
        self.after_step()

    def after_step(self) -> None:
        """Once per accepted step, after it is recorded: the place for per-step checks."""
        self.check_stop()

    def step_statistics(self) -> dict[str, Any]:
        """What the run's JSON reports under ``step_control``."""
        exp = self.system.wiring.scenario.experiment
        sizes = sorted(self.step_counts)
        out: dict[str, Any] = {
            "mode": exp.step_control if self.fallback is None else "fixed (fallback)",
            "extrapolation": exp.extrapolation,
            "grid_unit_s": self.unit,
            "accepted_steps": self.accepted,
            "rejected_steps": self.rejected,
            "fmu_do_steps": self.do_steps,
            "smallest_step_s": sizes[0] * self.unit if sizes else None,
            "largest_step_s": sizes[-1] * self.unit if sizes else None,
            "mean_step_s": (self.k * self.unit / self.accepted) if self.accepted else None,
        }
        if exp.step_control == "adaptive":
            out.update(atol=self.atol, rtol=self.rtol, min_step=exp.min_step,
                       max_step=exp.max_step,
                       accepted_above_tolerance_at_min_step=self.above_tolerance)
        if self.rates.multi:
            out["periods_s"] = {k: r * exp.step for k, r in self.rates.ratio.items()}
        if self.fallback is not None:
            out["fallback"] = self.fallback
        return out


def _bisect(breaks: list[int], n: int) -> int:
    import bisect

    return bisect.bisect_right(breaks, n)
