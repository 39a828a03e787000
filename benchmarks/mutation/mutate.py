#!/usr/bin/env python3
"""Mutation testing of the master core: does the test suite notice when the code is wrong?

A small AST mutator (no third-party tool): every mutation site of the target modules is
changed one at a time in a scratch copy of the repository, the tests that execute the
mutated line are run, and the mutant is *killed* when one of them fails (or the run times
out) and *survives* when all pass. The score is killed / (killed + survived).

    python benchmarks/mutation/mutate.py                      # master core, master tests
    python benchmarks/mutation/mutate.py --modules ftcosim/master/events.py --list
    python benchmarks/mutation/mutate.py --repo /path/to/other/checkout --out out/mut-before

The repository is never modified: the scratch copy lives in a temporary folder that is
removed at the end. Results go to ``<out>/mutants.json`` and ``<out>/report.md``
(default ``out/mutation/``). Not part of the test suite: a full run takes 15-40 minutes
on a 2-core machine.

How it stays fast: one process imports pytest, numpy and fmpy once and forks a child per
mutant (so each child starts warm and imports ``ftcosim`` fresh from the scratch copy); a
first traced run records which tests execute which lines of the target modules, so each
mutant runs only the tests that reach it, fastest first, stopping at the first failure;
the mock FMUs are built once and shared by every child.

Operators (each site gives one mutant): comparison swaps (< <=, > >=, == !=, in / not in,
is / is not), arithmetic swaps (+ -, * /, // /), ``x +- c`` -> ``x``, ``and`` <-> ``or``,
``not x`` -> ``x``, ``-x`` -> ``x``, numeric constants (0 <-> 1, n -> n + 1, tolerances
below 1e-3 -> 0, other floats -> x + 1), ``math.floor`` / ``math.ceil`` -> ``round`` and
``floor`` <-> ``ceil``, ``max`` <-> ``min``, ``if c:`` -> ``if False:``, ``True`` <->
``False``, ``break`` <-> ``continue``, and deletion of call statements and of assignments
to attributes or items (state updates). Not mutated: docstrings, string constants,
f-strings and logging calls (messages), annotations, ``__all__``.
"""
from __future__ import annotations

import argparse
import ast
import copy
import datetime
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
#: The master core: the step plan and its executors (plan, algorithms, stepper, loopgen,
#: values), events, system ordering, recording, signal sources, validation; Model
#: Exchange solving (odesolvers, me, memembers, megroup, mecompile, the mespec keys) and
#: isolation (isolate, hostpool, the child's fmuhost, watchdog, the guardspec keys).
DEFAULT_MODULES = tuple(f"ftcosim/master/{m}.py" for m in (
    "plan", "algorithms", "stepper", "loopgen", "values", "events", "system", "sampling",
    "sinks", "rawfile", "results", "csvwriter", "signals", "validate", "fmufile", "variables",
    "coercion", "wiring", "rules_settings", "rules_wiring", "rules_events",
    "odesolvers", "me", "memembers", "megroup", "mecompile", "mespec",
    "isolate", "hostpool", "fmuhost", "watchdog", "guardspec"))
#: Test files run against the mutants: the master's own tests on mock FMUs (the paper
#: loop tests need the real FMUs built, which would cost a minute per child), and the
#: tests of streamed results, parameter values, bad input and interrupts, Model Exchange
#: (the Reference FMUs of /work/shared/tools/fmusim, cached), isolation, real-time pacing
#: and step control.
DEFAULT_TESTS = "tests/test_master_*.py"
EXCLUDE_TESTS = ("tests/test_master_paper.py",)
EXTRA_TESTS = ("tests/test_mutants_*.py", "tests/test_step_plans.py",
               "tests/test_recorder_stream.py", "tests/test_result_sinks.py",
               "tests/test_parameter_values.py", "tests/test_bad_inputs.py",
               "tests/test_interrupts.py", "tests/test_me_master.py",
               "tests/test_isolation.py", "tests/test_realtime.py",
               "tests/test_step_control.py")
#: Modules that run in a child process the tests start (not traced): each of their
#: mutants runs the tests that execute the line starting that child (module, a text of
#: that line), as well as any test reaching the line in process.
CHILD_SIDE = {"ftcosim/master/fmuhost.py": ("ftcosim/master/hostpool.py",
                                            '"ftcosim.master.fmuhost"')}
#: Lines no test reaches in process that tests run in a child interpreter of their own
#: (a crash or a hung call in process ends the process): such a line's mutants run the
#: tests whose ids start with one of these.
CHILD_TESTS = {"ftcosim/master/watchdog.py": (
    "tests/test_isolation.py::test_in_process_",
    "tests/test_isolation.py::test_ctrl_c_ends_a_hung_call[False")}
COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "out", "build", "__pycache__",
                                     "*.pyc", ".pytest_cache", ".hypothesis", "*.fmu",
                                     ".ruff_cache", "*.egg-info")


# ---- mutation sites -------------------------------------------------------------------
@dataclass
class Mutant:
    module: str
    index: int
    line: int
    operator: str
    before: str
    after: str
    source: str = ""          # the stripped source line, the mutant's stable name
    function: str = ""        # qualified name of the enclosing def or class ("<module>")
    context: str = ""         # hash of the line and its code neighbours (entry_context)
    nth: int = 1              # 1 for the first mutant of this line with this change, 2 ...
    status: str = "pending"   # killed | survived | timeout | uncovered | equivalent
    tests_run: int = 0
    killer: str = ""
    seconds: float = 0.0
    note: str = ""


_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
        ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.In: ast.NotIn, ast.NotIn: ast.In,
        ast.Is: ast.IsNot, ast.IsNot: ast.Is}
_BIN = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
        ast.FloorDiv: ast.Div}
_SYMBOL = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
           ast.NotEq: "!=", ast.In: "in", ast.NotIn: "not in", ast.Is: "is",
           ast.IsNot: "is not", ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/",
           ast.FloorDiv: "//"}
_LOG_METHODS = {"debug", "info", "warning", "error", "exception", "critical", "log"}


def _is_docstring(node: ast.AST, parent: ast.AST | None) -> bool:
    return (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str))


def _skip_subtree(node: ast.AST) -> bool:
    """Subtrees that are messages, annotations or declarations, never mutated."""
    if isinstance(node, ast.JoinedStr):
        return True
    if isinstance(node, ast.Call):
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr in _LOG_METHODS:
            return True
    if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
        return True
    return False


def _call_name(node: ast.Call) -> str:
    f = node.func
    if isinstance(f, ast.Name):
        return f.id
    if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
        return f"{f.value.id}.{f.attr}"
    return ""


class _Sites(ast.NodeVisitor):
    """Enumerates (node path, operator, description) of every mutation site in order."""

    def __init__(self) -> None:
        self.sites: list[tuple[int, str, str, str, int]] = []  # (node id, op, before, after, line)
        self._ids: dict[int, int] = {}
        self._count = 0

    def _id(self, node: ast.AST) -> int:
        key = id(node)
        if key not in self._ids:
            self._ids[key] = len(self._ids)
        return self._ids[key]

    def add(self, node: ast.AST, op: str, before: str, after: str) -> None:
        self.sites.append((self._id(node), op, before, after, getattr(node, "lineno", 0)))

    def generic_visit(self, node: ast.AST) -> None:
        for name, value in ast.iter_fields(node):
            if name in ("annotation", "returns", "decorator_list"):
                continue
            items = value if isinstance(value, list) else [value]
            for item in items:
                if isinstance(item, ast.AST):
                    if _skip_subtree(item) or _is_docstring(item, node):
                        self._id(item)
                        continue
                    self.visit(item)

    def visit_Compare(self, node: ast.Compare) -> None:
        for i, op in enumerate(node.ops):
            if type(op) in _CMP:
                self.add(node, f"cmp{i}", _SYMBOL[type(op)], _SYMBOL[_CMP[type(op)]])
        self.generic_visit(node)

    def visit_BinOp(self, node: ast.BinOp) -> None:
        if type(node.op) in _BIN:
            self.add(node, "binop", _SYMBOL[type(node.op)], _SYMBOL[_BIN[type(node.op)]])
        if isinstance(node.op, (ast.Add, ast.Sub)) and isinstance(node.right, ast.Constant) \
                and isinstance(node.right.value, (int, float)) \
                and not isinstance(node.right.value, bool):
            self.add(node, "drop_offset", ast.unparse(node), ast.unparse(node.left))
        self.generic_visit(node)

    def visit_BoolOp(self, node: ast.BoolOp) -> None:
        self.add(node, "boolop", "and" if isinstance(node.op, ast.And) else "or",
                 "or" if isinstance(node.op, ast.And) else "and")
        self.generic_visit(node)

    def visit_UnaryOp(self, node: ast.UnaryOp) -> None:
        if isinstance(node.op, (ast.Not, ast.USub)):
            self.add(node, "unary", ast.unparse(node), ast.unparse(node.operand))
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        v = node.value
        if isinstance(v, bool):
            self.add(node, "const", repr(v), repr(not v))
        elif isinstance(v, (int, float)):
            self.add(node, "const", repr(v), repr(_new_number(v)))

    def visit_Call(self, node: ast.Call) -> None:
        name = _call_name(node)
        swaps = {"math.floor": ["round", "math.ceil"], "math.ceil": ["round", "math.floor"],
                 "max": ["min"], "min": ["max"]}
        for new in swaps.get(name, []):
            self.add(node, f"call:{new}", name, new)
        self.generic_visit(node)

    def visit_If(self, node: ast.If) -> None:
        self.add(node, "if_false", f"if {ast.unparse(node.test)}:", "if False:")
        self.generic_visit(node)

    def visit_Break(self, node: ast.Break) -> None:
        self.add(node, "loopctl", "break", "continue")

    def visit_Continue(self, node: ast.Continue) -> None:
        self.add(node, "loopctl", "continue", "break")

    def visit_Expr(self, node: ast.Expr) -> None:
        if isinstance(node.value, ast.Call):
            self.add(node, "delete", ast.unparse(node), "pass")
        self.generic_visit(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        if all(isinstance(t, (ast.Attribute, ast.Subscript)) for t in node.targets):
            self.add(node, "delete", ast.unparse(node).splitlines()[0], "pass")
        self.generic_visit(node)

    def visit_AugAssign(self, node: ast.AugAssign) -> None:
        self.add(node, "delete", ast.unparse(node), "pass")
        self.generic_visit(node)


def _new_number(v: int | float) -> int | float:
    if isinstance(v, int):
        return 1 if v == 0 else 0 if v == 1 else v + 1
    if v == 0.0:
        return 1.0
    if abs(v) < 1e-3:
        return 0.0
    return v + 1.0


def _apply(tree: ast.Module, site: tuple[int, str, str, str, int]) -> ast.Module:
    """A copy of ``tree`` with the mutation ``site`` applied."""
    target_id, op = site[0], site[1]
    new = copy.deepcopy(tree)
    finder = _Sites()
    finder.visit(new)
    # Node ids are assigned in the same traversal order on the copy: map back by position.
    by_pos = {pos: key for key, pos in finder._ids.items()}
    key = by_pos[target_id]
    node = next(n for n in ast.walk(new) if id(n) == key)
    _Mutator(node, op).visit(new)
    ast.fix_missing_locations(new)
    return new


class _Mutator(ast.NodeTransformer):
    def __init__(self, target: ast.AST, op: str):
        self.target, self.op = target, op

    def visit(self, node: ast.AST) -> ast.AST:
        if node is not self.target:
            return super().visit(node)
        op = self.op
        if op.startswith("cmp"):
            i = int(op[3:])
            node.ops[i] = _CMP[type(node.ops[i])]()
        elif op == "binop":
            node.op = _BIN[type(node.op)]()
        elif op == "drop_offset":
            return node.left
        elif op == "boolop":
            node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        elif op == "unary":
            return node.operand
        elif op == "const":
            v = node.value
            node.value = (not v) if isinstance(v, bool) else _new_number(v)
        elif op.startswith("call:"):
            new = op[5:]
            node.func = ast.parse(new, mode="eval").body
        elif op == "if_false":
            node.test = ast.Constant(False)
        elif op == "loopctl":
            return ast.Continue() if isinstance(node, ast.Break) else ast.Break()
        elif op == "delete":
            return ast.Pass()
        return node


def _scopes(tree: ast.Module) -> list[tuple[int, int, str]]:
    """(first line, last line, qualified name) of every def and class."""
    out: list[tuple[int, int, str]] = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}.{child.name}" if prefix else child.name
                out.append((child.lineno, child.end_lineno or child.lineno, name))
                walk(child, name)
            else:
                walk(child, prefix)

    walk(tree, "")
    return out


def _function_of(line: int, scopes: list[tuple[int, int, str]]) -> str:
    inside = [s for s in scopes if s[0] <= line <= s[1]]
    return max(inside)[2] if inside else "<module>"


def entry_context(lines: list[str], line: int) -> str:
    """8 hex digits naming a line with its neighbours: the nearest code line (not blank,
    not a comment) before and after it, stripped. An identical line elsewhere in the same
    function with other neighbours gets another context."""
    def code(i: int, step: int) -> str:
        while 0 <= i < len(lines):
            text = lines[i].strip()
            if text and not text.startswith("#"):
                return text
            i += step
        return ""

    cur = lines[line - 1].strip() if 0 < line <= len(lines) else ""
    text = "\n".join((code(line - 2, -1), cur, code(line, 1)))
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def enumerate_mutants(root: Path, modules: list[str]) -> tuple[list[Mutant], dict]:
    mutants, trees = [], {}
    for mod in modules:
        text = (root / mod).read_text(encoding="utf-8")
        lines = text.splitlines()
        tree = ast.parse(text)
        sites = _Sites()
        sites.visit(tree)
        trees[mod] = (tree, sites.sites)
        scopes = _scopes(tree)
        on_line: dict[tuple[int, str, str, str], int] = {}
        for i, (_nid, op, before, after, line) in enumerate(sites.sites):
            key = (line, op, before, after)
            on_line[key] = on_line.get(key, 0) + 1
            mutants.append(Mutant(mod, i, line, op, before, after,
                                  source=lines[line - 1].strip() if line else "",
                                  function=_function_of(line, scopes),
                                  context=entry_context(lines, line), nth=on_line[key]))
    return mutants, trees


EQUIVALENT = HERE / "equivalent.txt"
RECHECK_PREFIX = "# last recheck:"


@dataclass
class Entry:
    """One line of equivalent.txt: the mutant it names and why it changes nothing."""

    line: int                 # line number in equivalent.txt
    key: tuple[str, str, str, str, str, str, int, str]
    reason: str

    def describe(self) -> str:
        module, function, source, op, before, after, nth, ctx = self.key
        return f"{module} | {function} | {source} | {op} | {before} -> {after} | {nth} | {ctx}"


def mutant_key(m: Mutant) -> tuple[str, str, str, str, str, str, int, str]:
    return (m.module, m.function, m.source, m.operator, m.before, m.after, m.nth, m.context)


def entry_text(m: Mutant, reason: str = "REASON") -> str:
    """The equivalent.txt line naming ``m``."""
    return (f"{m.module} | {m.function} | {m.source} | {m.operator} | {m.before} -> {m.after}"
            f" | {m.nth} | {m.context} | {reason}")


def load_equivalent(path: Path = EQUIVALENT) -> list[Entry]:
    """Reviewed survivors that no test can kill (the program behaves the same).

    One per line: ``module | function | source line | operator | before -> after | n |
    context | reason``: ``function`` is the qualified name of the enclosing def or class,
    ``n`` counts the mutants of that line with the same change (1 for the first, in the
    line's order), ``context`` is :func:`entry_context` of the line (its text and its code
    neighbours). Lines starting with # are comments. :func:`match_entries` checks that
    each entry names exactly one mutant of today's code.
    """
    out: list[Entry] = []
    if not path.is_file():
        return out
    for no, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        # a source line may hold " | " itself (the or operator): its fields are the middle
        parts = [x.strip() for x in raw.split(" | ")]
        if len(parts) < 8 or " -> " not in parts[-4] or not parts[-3].isdigit():
            raise SystemExit(f"{path.name}:{no}: not an entry (module | function | source | "
                             f"operator | before -> after | n | context | reason): {raw[:80]}")
        module, function = parts[0], parts[1]
        op, change, nth, ctx, reason = parts[-5:]
        source = " | ".join(parts[2:-5])
        before, after = (x.strip() for x in change.split(" -> ", 1))
        out.append(Entry(no, (module, function, source, op, before, after, int(nth), ctx),
                         reason))
    return out


def last_recheck(path: Path = EQUIVALENT) -> str:
    """What the ``# last recheck:`` line of equivalent.txt says (date, commit, how)."""
    if path.is_file():
        for raw in path.read_text(encoding="utf-8").splitlines():
            if raw.startswith(RECHECK_PREFIX):
                return raw[len(RECHECK_PREFIX):].strip()
    return "never"


def match_entries(mutants: list[Mutant], entries: list[Entry], modules: list[str],
                  path: Path = EQUIVALENT) -> tuple[dict[tuple[str, int], Entry], list[str]]:
    """(mutant id -> its entry, problems): every entry of ``modules`` must name exactly one
    mutant, and no mutant may be named twice. Entries of other modules are not checked."""
    by_key: dict[tuple, list[Mutant]] = {}
    for m in mutants:
        by_key.setdefault(mutant_key(m), []).append(m)
    found: dict[tuple[str, int], Entry] = {}
    problems = []
    for e in entries:
        if e.key[0] not in modules:
            continue
        hits = by_key.get(e.key, [])
        if not hits:
            problems.append(f"{path.name}:{e.line}: matches no mutant of today's code: "
                            f"{e.describe()}")
        elif len(hits) > 1:
            problems.append(f"{path.name}:{e.line}: matches {len(hits)} mutants (lines "
                            f"{', '.join(str(m.line) for m in hits)}): {e.describe()}")
        else:
            mid = (hits[0].module, hits[0].index)
            if mid in found:
                problems.append(f"{path.name}:{e.line}: names the same mutant as line "
                                f"{found[mid].line}: {e.describe()}")
            found[mid] = e
    return found, problems


def checked_entries(mutants: list[Mutant], modules: list[str],
                    path: Path = EQUIVALENT) -> dict[tuple[str, int], Entry]:
    """The entries of ``modules`` by mutant id; exits with one line per stale entry."""
    found, problems = match_entries(mutants, load_equivalent(path), modules, path)
    if problems:
        raise SystemExit("\n".join(problems) + f"\n{len(problems)} stale entries in "
                         f"{path}: fix or remove them (--list --entries prints the entry of "
                         "every mutant)")
    return found


def mark_equivalent(mutants: list[Mutant], known: dict[tuple[str, int], Entry],
                    when: str) -> None:
    """Listed mutants a run found alive are equivalent; killed ones keep their status and
    are reported (their entry is wrong)."""
    for m in mutants:
        e = known.get((m.module, m.index))
        if e is None:
            continue
        if m.status in ("survived", "uncovered", "equivalent"):
            m.status, m.note = "equivalent", f"{e.reason} ({when})"
        elif m.status in ("killed", "timeout"):
            m.note = (m.note + "; " if m.note else "") + \
                f"listed in equivalent.txt line {e.line}, but killed: remove the entry"


# ---- running --------------------------------------------------------------------------
def _child_pytest(scratch: Path, args: list[str], plugins: list | None = None) -> int:
    """In a forked child: run pytest on the scratch copy, return its exit code."""
    os.chdir(scratch)
    sys.dont_write_bytecode = True
    sys.path.insert(0, str(scratch))
    # Processes the tests start (the ftcosim command, python -m, an isolated FMU's host)
    # import this copy too, not the editable install's checkout, from any folder.
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(scratch), *filter(None, [os.environ.get("PYTHONPATH")])])
    import pytest

    if os.environ.get(NATIVE_CACHE_ENV):
        _serve_native(Path(os.environ[NATIVE_CACHE_ENV]))

    return int(pytest.main(["-q", "-p", "no:randomly", "-p", "no:cacheprovider",
                            "--no-header", "-o", "addopts=", "-W", "ignore", *args],
                           plugins=plugins or []))


def _spawn(fn) -> int:
    """Fork a child that runs ``fn()`` (returns an exit code) in its own process group."""
    pid = os.fork()
    if pid == 0:  # child
        code = 3
        try:
            os.setpgid(0, 0)
            if not os.environ.get("MUTATE_DEBUG"):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 1)
                os.dup2(devnull, 2)
            code = fn()
        except BaseException:  # noqa: BLE001 - the child must exit whatever happens
            code = 3
        finally:
            # No atexit handlers: those copied from the parent (temporary folders) are not
            # the child's to run; everything the child leaves is inside the parent's tmp.
            os._exit(code)
    return pid


def _reap(pid: int, deadline: float, block: bool = False) -> tuple[bool, int | None]:
    """(finished, exit code); exit code None when killed at ``deadline``."""
    done, status = os.waitpid(pid, 0 if block else os.WNOHANG)
    if done:
        return True, os.waitstatus_to_exitcode(status)
    if time.monotonic() > deadline:
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        return True, None
    return False, None


def _fork(fn, timeout: float) -> tuple[int | None, float]:
    """Run ``fn()`` in a forked child and wait; exit code None on timeout."""
    t0 = time.monotonic()
    pid = _spawn(fn)
    try:
        while True:
            finished, code = _reap(pid, t0 + timeout)
            if finished:
                pid = 0
                return code, time.monotonic() - t0
            time.sleep(0.02)
    finally:
        if pid:  # interrupted (Ctrl-C, SIGTERM): the child must not outlive the run
            _kill(pid)


def _kill(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


class _Tracer:
    """pytest plugin recording, per test, the lines of the target files it executes."""

    def __init__(self, files: dict[str, str]):
        self.files = files          # absolute path -> module key
        self.current = "<collection>"
        self.lines: dict[str, set[tuple[str, int]]] = {}
        self.durations: dict[str, float] = {}
        self.outcomes: dict[str, str] = {}

    def _local(self, frame, event, arg):
        if event == "line":
            self.lines.setdefault(self.current, set()).add(
                (self.files[frame.f_code.co_filename], frame.f_lineno))
        return self._local

    def _global(self, frame, event, arg):
        if frame.f_code.co_filename in self.files:
            self.lines.setdefault(self.current, set()).add(
                (self.files[frame.f_code.co_filename], frame.f_lineno))
            return self._local
        return None

    def start(self) -> None:
        import threading
        sys.settrace(self._global)
        threading.settrace(self._global)

    def pytest_runtest_logstart(self, nodeid, location) -> None:
        self.current = nodeid
        self._t0 = time.monotonic()

    def pytest_runtest_logreport(self, report) -> None:
        if report.when == "call" or report.outcome != "passed":
            self.outcomes.setdefault(report.nodeid, report.outcome)
            if report.outcome != "passed":
                self.outcomes[report.nodeid] = report.outcome

    def pytest_runtest_logfinish(self, nodeid, location) -> None:
        self.durations[nodeid] = time.monotonic() - self._t0
        self.current = "<between>"


def trace_coverage(scratch: Path, modules: list[str], tests: list[str], out: Path,
                   timeout: float) -> dict:
    files = {str((scratch / m).resolve()): m for m in modules}
    result_file = out / "coverage.json"

    def run() -> int:
        tracer = _Tracer(files)
        tracer.start()  # before pytest imports conftest: module-level lines count too
        code = _child_pytest(scratch, tests, [tracer])
        sys.settrace(None)
        data = {"lines": {k: sorted(v) for k, v in tracer.lines.items()},
                "durations": tracer.durations, "outcomes": tracer.outcomes, "code": code}
        result_file.write_text(json.dumps(data))
        return code

    code, _ = _fork(run, timeout)
    if code is None or not result_file.is_file():
        raise SystemExit(f"the traced baseline run failed (exit {code})")
    data = json.loads(result_file.read_text())
    failed = [n for n, o in data["outcomes"].items() if o == "failed"]
    if data["code"] not in (0,) or failed:
        raise SystemExit(f"the unmutated tests do not pass (exit {data['code']}): {failed[:5]}")
    return data


def _tests_for(m: Mutant, cover: dict[tuple[str, int], list[str]],
               durations: dict[str, float], lines_of: dict[tuple[str, int], set[int]]) -> list[str]:
    nodes: set[str] = set()
    for line in lines_of.get((m.module, m.line), {m.line}):
        nodes.update(cover.get((m.module, line), []))
    if "<collection>" in nodes or "<between>" in nodes:
        return ["ALL"]
    return sorted(nodes, key=lambda n: (durations.get(n, 1e9), n))


def _statement_lines(tree: ast.Module) -> dict[int, set[int]]:
    """For each line, the lines of the innermost statement containing it (a multi-line
    expression is traced at its statement's lines)."""
    out: dict[int, set[int]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.stmt) and hasattr(node, "end_lineno"):
            body_start = min((s.lineno for f in ("body", "orelse", "finalbody", "handlers")
                              for s in getattr(node, f, []) or []), default=node.end_lineno + 1)
            span = set(range(node.lineno, min(node.end_lineno, body_start - 1) + 1))
            for line in span:
                if line not in out or len(span) < len(out[line]):
                    out[line] = span
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repo", type=Path, default=REPO, help="checkout to test (default: this one)")
    ap.add_argument("--modules", nargs="+", default=list(DEFAULT_MODULES))
    ap.add_argument("--tests", nargs="+", default=None,
                    help=f"test files (default: {DEFAULT_TESTS} without {EXCLUDE_TESTS}, "
                         f"and {', '.join(EXTRA_TESTS)})")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "mutation")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--only", nargs="*", default=None,
                    help="run only mutants with these ids (module:index)")
    ap.add_argument("--timeout-factor", type=float, default=5.0)
    ap.add_argument("--jobs", type=int, default=1, help="mutants tested at once (default 1)")
    ap.add_argument("--rescore", nargs="+", type=Path, metavar="MUTANTS_JSON", default=None,
                    help="write the report again from earlier runs' mutants.json (a later "
                         "file's results replace an earlier one's for the mutants it ran), "
                         "with equivalent.txt as it is now; runs nothing")
    ap.add_argument("--deselect", nargs="+", default=[], metavar="NODEID",
                    help="leave these tests out (pytest node ids), e.g. a test that fails "
                         "on the unmutated code for a reason of its own (named in the report)")
    ap.add_argument("--entries", action="store_true",
                    help="with --list: print each mutant as its equivalent.txt entry")
    ap.add_argument("--skip-equivalent", action="store_true",
                    help="do not run the mutants listed in equivalent.txt (by default they "
                         "are run like any other: a listed one that a test kills counts as "
                         "killed and its entry is reported as wrong)")
    ap.add_argument("--check-equivalent", action="store_true",
                    help="run only the mutants listed in equivalent.txt (with --only: "
                         "those of them)")
    args = ap.parse_args(argv)
    # Started in the background, a shell leaves SIGINT ignored: let INT and TERM end the
    # run through the cleanup below (the scratch copies are removed).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))

    repo = args.repo.resolve()
    mutants, trees = enumerate_mutants(repo, args.modules)
    equivalent = repo / EQUIVALENT.relative_to(REPO)
    listed = checked_entries(mutants, args.modules, equivalent)
    if args.list:
        for m in mutants:
            mark = " [equivalent]" if (m.module, m.index) in listed else ""
            print(f"{m.module}:{m.index} {entry_text(m, '')[:-3]}" if args.entries else
                  f"{m.module}:{m.index} line {m.line} {m.operator}: {m.before} -> "
                  f"{m.after}{mark}")
        print(f"{len(mutants)} mutants, {len(listed)} listed as equivalent")
        return 0
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.rescore:
        return rescore(args.rescore, out, repo, mutants, listed, equivalent)
    tests = (args.tests or default_tests(repo)) + [f"--deselect={d}" for d in args.deselect]

    tmp = Path(tempfile.mkdtemp(prefix="ftcosim-mutation-"))
    try:
        scratch = tmp / "repo"
        shutil.copytree(repo, scratch, ignore=COPY_IGNORE)
        # The Reference FMUs of tests/test_me_master.py are cached in the usual temporary
        # folder (built once by /work/shared/tools/fmusim/build.sh), not in each child's.
        os.environ.setdefault("FTCOSIM_FMUSIM_DIR",
                              str(Path(tempfile.gettempdir()) / "fmusim"))
        os.environ["TMPDIR"] = str(tmp / "t")
        (tmp / "t").mkdir()
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        # Native FMUs the tests build get linux64 binaries only (no cross build per child):
        # no master module depends on the win64 or aarch64 binaries.
        os.environ["WIN64_CC"] = "ftcosim-mutation-no-cross-compiler"
        os.environ["AARCH64_CC"] = "ftcosim-mutation-no-cross-compiler"
        os.environ["PYTHONDONTWRITEBYTECODE"] = "1"
        os.environ["MPLBACKEND"] = "Agg"
        tempfile.tempdir = None
        _share_mocks(scratch, tmp / "mocks")
        _share_native(scratch, tmp / "native")
        import fmpy.fmi2  # noqa: F401
        import numpy  # noqa: F401  - warm imports, inherited by every fork
        import pytest  # noqa: F401

        # Before any FMU is loaded: a pythonfmu FMU's embedded interpreter would otherwise
        # import the pythonfmu copy inside the FMU's resources (no builder binaries).
        import pythonfmu.builder  # noqa: F401
        try:
            import hypothesis  # noqa: F401
        except ImportError:
            pass

        t0 = time.monotonic()
        print(f"tracing {len(tests)} test files over {len(args.modules)} modules ...",
              flush=True)
        spawners = [s for m, (s, _t) in CHILD_SIDE.items()
                    if m in args.modules and s not in args.modules]
        cov = trace_coverage(scratch, args.modules + spawners, tests, out, timeout=1800)
        base = time.monotonic() - t0
        cover: dict[tuple[str, int], list[str]] = {}
        for node, lines in cov["lines"].items():
            for mod, line in lines:
                cover.setdefault((mod, line), []).append(node)
        lines_of = {}
        for mod, (tree, _s) in trees.items():
            for line, span in _statement_lines(tree).items():
                lines_of[(mod, line)] = span
        _child_side_cover(scratch, trees, cover, list(cov["durations"]))
        _import_time_cover(trees, cover)
        total_time = sum(cov["durations"].values())
        print(f"baseline: {len(cov['durations'])} tests pass in {base:.0f} s", flush=True)

        _identity_check(scratch, trees, cover, tests, total_time)

        selected = mutants if args.only is None else [
            m for m in mutants if f"{m.module}:{m.index}" in set(args.only)]
        if args.check_equivalent:
            selected = [m for m in selected if (m.module, m.index) in listed]
        today = datetime.date.today().isoformat()
        if args.skip_equivalent:
            # Each listed mutant would run every test reaching it: a quick run skips them.
            for m in selected:
                if (m.module, m.index) in listed:
                    m.status = "equivalent"
            when = f"not rerun; last recheck: {last_recheck(equivalent)}"
            print(f"{sum(m.status == 'equivalent' for m in selected)} mutants listed as "
                  "equivalent are not run (--skip-equivalent)", flush=True)
            selected_run = [m for m in selected if m.status != "equivalent"]
        else:
            when = f"rechecked {today}"
            selected_run = selected
        _run_mutants(selected_run, trees, scratch, tmp, tests, cov, cover, lines_of, args.jobs,
                     args.timeout_factor,
                     lambda: _write(out, selected, repo, tests, base, listed, when))
        _write(out, selected, repo, tests, base, listed, when)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _identity_check(scratch: Path, trees: dict, cover: dict, tests: list[str],
                    total_time: float) -> None:
    """Mutants are written with ast.unparse: the unmutated modules written that way must
    pass their tests, or every mutant of them would look killed. All at once first (one
    run of the tests reaching any of them); module by module only to name the one that
    fails."""
    def identity(mods: list[str]) -> tuple[int | None, float, int]:
        nodes = sorted({n for (m_, _l), ns in cover.items() if m_ in mods for n in ns}
                       - {"<collection>", "<between>"})
        originals = {m_: (scratch / m_).read_bytes() for m_ in mods}
        try:
            for m_ in mods:
                (scratch / m_).write_text(ast.unparse(trees[m_][0]), encoding="utf-8")
            args_ = ["-x", *(nodes or tests)]
            code, secs = _fork(lambda a=args_: _child_pytest(scratch, a),
                               60.0 + 5 * total_time)
        finally:
            for m_, data in originals.items():
                (scratch / m_).write_bytes(data)
        return code, secs, len(nodes)

    code, secs, n_nodes = identity(list(trees))
    if code != 0:
        for mod in trees:
            if identity([mod])[0] != 0:
                raise SystemExit(f"{mod}: the unparsed, unmutated module fails its tests")
        raise SystemExit("the unparsed, unmutated modules fail their tests together")
    print(f"identity check: {len(trees)} modules as unparsed, {n_nodes} tests pass "
          f"({secs:.0f} s)", flush=True)


def default_tests(repo: Path) -> list[str]:
    """The default test files of ``repo`` (globs expanded, EXCLUDE_TESTS left out)."""
    found: list[str] = []
    for pattern in (DEFAULT_TESTS, *EXTRA_TESTS):
        for p in sorted(repo.glob(pattern)):
            name = str(p.relative_to(repo))
            if name not in EXCLUDE_TESTS and name not in found:
                found.append(name)
    return found


def _run_mutants(selected: list[Mutant], trees: dict, scratch: Path, tmp: Path, tests: list[str],
                 cov: dict, cover: dict, lines_of: dict, jobs: int, timeout_factor: float,
                 report: Any) -> None:
    """Test every mutant of ``selected`` (``jobs`` at once), setting its status."""
    total_time = sum(cov["durations"].values())
    # One scratch copy per parallel job: each holds at most one mutated file at a time.
    slots = [scratch]
    for i in range(1, max(1, jobs)):
        slots.append(tmp / f"repo{i}")
        shutil.copytree(scratch, slots[-1])
    free = list(slots)
    running: dict[int, tuple[Mutant, Path, bytes, float, float]] = {}
    queue = list(selected)
    try:
        _run_queue(queue, running, free, selected, trees, tests, cov, cover, lines_of,
                   total_time, timeout_factor, report)
    finally:
        for pid in list(running):  # interrupted: no child outlives the run
            _kill(pid)


def _run_queue(queue: list[Mutant], running: dict, free: list[Path], selected: list[Mutant],
               trees: dict, tests: list[str], cov: dict, cover: dict, lines_of: dict,
               total_time: float, timeout_factor: float, report: Any) -> None:
    done_count = 0
    while queue or running:
        while queue and free:
            m = queue.pop(0)
            nodes = _tests_for(m, cover, cov["durations"], lines_of)
            if not nodes:
                m.status = "uncovered"
                done_count += 1
                continue
            slot = free.pop()
            tree, sites = trees[m.module]
            target = slot / m.module
            original = target.read_bytes()
            target.write_text(ast.unparse(_apply(tree, sites[m.index])), encoding="utf-8")
            run_nodes = tests if nodes == ["ALL"] else nodes
            budget = total_time if nodes == ["ALL"] else \
                sum(cov["durations"].get(x, 5.0) for x in nodes)
            m.tests_run = len(run_nodes)
            killer_file = slot.parent / f"{slot.name}.killer"
            killer_file.unlink(missing_ok=True)
            pid = _spawn(lambda a=("-x", *run_nodes), r=slot, f=killer_file: _child_pytest(
                r, list(a), [_Killer(f)]))
            t0 = time.monotonic()
            running[pid] = (m, slot, original, t0, t0 + 30.0 + timeout_factor * budget)
        for pid in list(running):
            m, slot, original, t0, deadline = running[pid]
            finished, code = _reap(pid, deadline)
            if not finished:
                continue
            del running[pid]
            (slot / m.module).write_bytes(original)
            free.append(slot)
            killer_file = slot.parent / f"{slot.name}.killer"
            if killer_file.is_file():
                m.killer = killer_file.read_text()
            m.seconds = round(time.monotonic() - t0, 2)
            if code is None:
                m.status = "timeout"
            elif code == 0:
                m.status = "survived"
            else:  # 1: a test failed; other codes: the mutant breaks collection/import
                m.status = "killed"
                m.note = "" if code == 1 else f"pytest exit {code}"
            done_count += 1
            print(f"[{done_count}/{len(selected)}] {m.module}:{m.index} line {m.line} "
                  f"{m.operator} {m.before!r} -> {m.after!r}: {m.status} "
                  f"({m.seconds:.1f} s)", flush=True)
            report()
        time.sleep(0.02)


class _Killer:
    """pytest plugin writing the first failing test's id to ``path`` (the killer)."""

    def __init__(self, path: Path):
        self.path = path

    def pytest_runtest_logreport(self, report) -> None:
        if report.failed and not self.path.exists():
            self.path.write_text(report.nodeid)

    def pytest_collectreport(self, report) -> None:
        if report.failed and not self.path.exists():
            self.path.write_text(f"{report.nodeid or '<collection>'} (collection)")


def _share_mocks(scratch: Path, cache: Path) -> None:
    """Build the mock FMUs once; every child gets them from ``mock_dir`` without a build."""
    code = ("import shutil, sys; sys.path.insert(0, 'tests'); "
            "from fixtures.mock_fmus import mock_dir; "
            f"shutil.copytree(mock_dir(), {str(cache)!r})")
    subprocess.run([sys.executable, "-c", code], cwd=scratch, check=True)
    sys.path.insert(0, str(scratch / "tests"))
    import fixtures.mock_fmus as mocks  # stdlib imports only: safe to hold in the parent

    mocks.mock_dir = lambda: cache


NATIVE_CACHE_ENV = "FTCOSIM_MUTATION_NATIVE"


def _share_native(scratch: Path, cache: Path) -> None:
    """Build the native FMUs (FMI 2 and 3, linux64) once from the scratch copy's sources:
    into ``scratch/fmus`` (what build_fmus.py puts there for the scenarios, less the
    pythonfmu twins) and a cache every child's ``build_native`` copies from instead of
    compiling (about 45 s per child otherwise). No master module is part of a build."""
    code = ("import sys; from pathlib import Path; "
            "from ftcosim.fmubuild.build import COMPONENTS; "
            "from ftcosim.fmubuild.native import build_native; "
            "[build_native(n, Path(sys.argv[1]) / f'fmi{f}', fmi=f) "
            "for f in (2, 3) for n in COMPONENTS]")
    subprocess.run([sys.executable, "-W", "ignore", "-c", code, str(cache)], cwd=scratch,
                   check=True)
    for fmi, folder in ((2, scratch / "fmus"), (3, scratch / "fmus" / "fmi3")):
        folder.mkdir(parents=True, exist_ok=True)
        for fmu in sorted((cache / f"fmi{fmi}").glob("*.fmu")):
            shutil.copy2(fmu, folder / fmu.name)
    os.environ[NATIVE_CACHE_ENV] = str(cache)


def _serve_native(cache: Path) -> None:
    """In a child: ``build_native`` of a default build (linux64, default compiler) copies
    the FMU built by :func:`_share_native`; any other build runs as usual."""
    import ftcosim.fmubuild.native as native

    build = native.build_native

    def cached(name: str, dest: Path, fmi: int = 2, cc: str | None = None,
               platforms: Any = None, validate: bool = True) -> Path:
        src = cache / f"fmi{fmi}" / f"{name}.fmu"
        if cc is not None or platforms is not None or not src.is_file():
            return build(name, dest, fmi, cc, platforms, validate)
        Path(dest).mkdir(parents=True, exist_ok=True)
        return Path(shutil.copy2(src, Path(dest) / f"{name}.fmu"))

    native.build_native = cached


def _import_time_cover(trees: dict, cover: dict) -> None:
    """A line run when its module is imported (a constant, a class attribute, a default
    value) is traced only in the test that imported the module first: its mutants run
    every test that reaches any line of that module."""
    for mod, (tree, _sites) in trees.items():
        in_body: set[int] = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
                in_body.update(range(node.body[0].lineno, (node.end_lineno or 0) + 1))
        users = sorted({n for (m_, _line), ns in cover.items() if m_ == mod for n in ns})
        last = max((getattr(n, "end_lineno", 0) or 0 for n in tree.body), default=0)
        for line in range(1, last + 1):
            if line not in in_body and cover.get((mod, line)):
                cover[(mod, line)] = users


def _child_side_cover(scratch: Path, trees: dict, cover: dict, nodes_run: list[str]) -> None:
    """Every line of a CHILD_SIDE module gets the tests that run the line starting its
    child process (the child is not traced); a line of a CHILD_TESTS module that no test
    reaches in process gets the tests named there."""
    for mod, prefixes in CHILD_TESTS.items():
        if mod not in trees:
            continue
        named = sorted(n for n in nodes_run if n.startswith(prefixes))
        n_lines = len((scratch / mod).read_text(encoding="utf-8").splitlines())
        for line in range(1, n_lines + 1):
            if named and not cover.get((mod, line)):
                cover[(mod, line)] = named
    for mod, (spawner, text) in CHILD_SIDE.items():
        if mod not in trees:
            continue
        source = (scratch / spawner).read_text(encoding="utf-8")
        spans = _statement_lines(ast.parse(source))
        starts = {line for i, raw in enumerate(source.splitlines(), 1) if text in raw
                  for line in spans.get(i, {i})}
        nodes = {n for line in starts for n in cover.get((spawner, line), [])}
        if not nodes:
            raise SystemExit(f"{mod}: no test runs {spawner}'s line with {text}")
        n_lines = len((scratch / mod).read_text(encoding="utf-8").splitlines())
        for line in range(1, n_lines + 1):
            cover[(mod, line)] = sorted(set(cover.get((mod, line), [])) | nodes)


def rescore(sources: list[Path], out: Path, repo: Path, mutants: list[Mutant],
            listed: dict[tuple[str, int], Entry], equivalent: Path) -> int:
    """The report again from earlier runs' results, with equivalent.txt as it is now.

    Results are matched to today's mutants by their entry key (function, line, change,
    context), else by module and index, and only when the mutant there is the same (line
    text, operator and change): a stale result is dropped."""
    today = {(m.module, m.index): m for m in mutants}
    by_key: dict[tuple, list[Mutant]] = {}
    for m in mutants:
        by_key.setdefault(mutant_key(m), []).append(m)
    merged: dict[tuple[str, int], Mutant] = {}
    for path in sources:
        for item in json.loads(path.read_text()):
            old = Mutant(**item)
            same = by_key.get(mutant_key(old), [])  # the mutant moved: an edit above it
            new = same[0] if len(same) == 1 else today.get((old.module, old.index))
            if new is None or (new.source, new.operator, new.before, new.after) != \
                    (old.source, old.operator, old.before, old.after):
                continue
            if old.status != "pending" or (new.module, new.index) not in merged:
                for field in ("status", "tests_run", "killer", "seconds"):
                    setattr(new, field, getattr(old, field))
                new.note = old.note if old.status != "equivalent" else ""
                merged[(new.module, new.index)] = new
    _write(out, sorted(merged.values(), key=lambda m: (m.module, m.index)), repo, [], None,
           listed, f"last recheck: {last_recheck(equivalent)}", sources=sources)
    print(f"report: {out / 'report.md'}")
    return 0


def _write(out: Path, mutants: list[Mutant], repo: Path, tests: list[str], base: float | None,
           listed: dict[tuple[str, int], Entry], when: str,
           sources: list[Path] | None = None) -> None:
    mark_equivalent(mutants, listed, when)
    (out / "mutants.json").write_text(json.dumps([asdict(m) for m in mutants], indent=1))
    done = [m for m in mutants if m.status != "pending"]
    origin = (f"Checkout: `{repo}`; tests: {', '.join(f'`{t}`' for t in tests)}; "
              f"baseline run {base:.0f} s.") if base is not None else \
        f"Rescored from {', '.join(f'`{p}`' for p in sources or [])}."
    lines = ["# Mutation testing of the master core", "", origin, "",
             "| module | mutants | killed | timeout | survived | not covered | equivalent | "
             "score | score without equivalent |",
             "|---|---|---|---|---|---|---|---|---|"]
    by_mod: dict[str, list[Mutant]] = {}
    for m in done:
        by_mod.setdefault(m.module, []).append(m)
    keys = ("killed", "timeout", "survived", "uncovered", "equivalent")

    def row(name: str, ms: list[Mutant]) -> str:
        c = {k: sum(m.status == k for m in ms) for k in keys}
        dead = c["killed"] + c["timeout"]
        raw = dead / max(1, len(ms))
        net = dead / max(1, len(ms) - c["equivalent"])
        return (f"| {name} | {len(ms)} | " + " | ".join(str(c[k]) for k in keys)
                + f" | {100 * raw:.1f} % | {100 * net:.1f} % |")

    for mod, ms in by_mod.items():
        lines.append(row(mod, ms))
    lines.append(row("**all**", done))
    n_eq = sum(m.status == "equivalent" for m in done)
    dead = sum(m.status in ("killed", "timeout") for m in done)
    wrong = [m for m in done if (m.module, m.index) in listed
             and m.status in ("killed", "timeout")]
    lines += ["", f"Killed / all: {dead} / {len(done)} = {100 * dead / max(1, len(done)):.1f} %; "
              f"killed / (all - equivalent): {dead} / {len(done) - n_eq} = "
              f"{100 * dead / max(1, len(done) - n_eq):.1f} %; {n_eq} equivalent ({when}).",
              "", "Score = (killed + timeout) / mutants; without equivalent = the same over the "
              "mutants not listed as equivalent in equivalent.txt (not covered counts as "
              "surviving). A listed mutant counts as equivalent only when this run found it "
              "alive (unless the run skipped the listed ones).", "",
              "## Surviving and not covered mutants", ""]
    for m in done:
        if m.status in ("survived", "uncovered"):
            lines.append(f"- `{m.module}:{m.index}` line {m.line} (`{m.function}`) "
                         f"`{m.source}`, {m.operator}: `{m.before}` -> `{m.after}` ({m.status})")
    if wrong:
        lines += ["", "## Listed as equivalent, but killed (remove their entries)", ""]
        for m in wrong:
            lines.append(f"- `{m.module}:{m.index}` line {m.line} `{m.source}`: `{m.before}` "
                         f"-> `{m.after}`: killed by `{m.killer or '?'}`")
    lines += ["", "## Equivalent mutants (reviewed)", ""]
    for m in done:
        if m.status == "equivalent":
            lines.append(f"- `{m.module}` line {m.line} (`{m.function}`) `{m.source}`: "
                         f"`{m.before}` -> `{m.after}`: {m.note}")
    (out / "report.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
