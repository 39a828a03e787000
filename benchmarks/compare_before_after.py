#!/usr/bin/env python3
"""Results before and after a change of the master: the same scenarios, byte for byte.

Runs every case twice, once with the ftcosim package of a baseline (a git revision,
extracted read-only with ``git archive``, or a folder holding an ``ftcosim/`` package)
and once with the work tree's, each in its own process and on the same FMUs, and compares
the result CSVs byte for byte (and the error messages of failing runs). Cases: the
scenarios of scenarios/ (20 s paper runs, Gauss-Seidel and Jacobi), the native FMI 3.0
FMUs and the pythonfmu twins on the paper loop, and the mock-FMU scenarios of the master
tests (signals, events on inputs, outputs and parameters, an explicit order,
``record.every``, failing FMUs).

    python benchmarks/compare_before_after.py                   # baseline: git HEAD
    python benchmarks/compare_before_after.py --baseline 9730355 --stop 5
    python benchmarks/compare_before_after.py --baseline-dir /tmp/old --only mock

Writes a report to out/benchmarks/compare_before_after.md (``--out`` to change) and
exits 1 if a case differs unexpectedly. Failing runs with ``record.every > 1`` are
expected to gain their last good step (issue 11) and are compared on the rows before it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCENARIOS = ROOT / "scenarios"
PAPER_STEMS = ["paper", "paper_base", "paper_ffdsc", "paper_fdsc", "paper_mb", "paper_pd",
               "paper_uncompensated", "fault_free"]

MOCK_EXTRAS = {
    "plain": ("", ""),
    "jacobi": ('algorithm = "jacobi"', ""),
    "order": ('order = ["gain", "int", "src"]', ""),
    "signals": ("", """
        [signals."int.w[1]"]
        type = "sine"
        amplitude = 0.5
        omega = 2.0
        phase = 0.3
        offset = 1.0
        [signals."int.w[2]"]
        type = "table"
        file = "{table}"
        """),
    "signals_jacobi": ('algorithm = "jacobi"', """
        [signals."int.w"]
        type = "step"
        time = [0.3, 0.55]
        before = [-1.0, 0.0]
        after = [1.0, 2.0]
        """),
    "ramp": ("", """
        [signals."int.w"]
        type = "ramp"
        slope = [1.0, -2.0]
        start = [0.2, 0.0]
        stop = [0.7, 1.0]
        offset = [0.5, 0.0]
        """),
    "events": ("", """
        [[events]]
        target = "int.u"
        action = "override"
        value = 5.0
        start = 0.2
        stop = 0.4
        [[events]]
        target = "int.x"
        action = "bias"
        value = 1.0
        start = 0.7
        [[events]]
        target = "gain.y"
        action = "scale"
        value = -2.0
        start = 0.5
        stop = 0.6
        [[events]]
        target = "gain.k"
        action = "override"
        value = 7.0
        start = 0.3
        stop = 0.8
        """),
    "events_every2": ("", """
        [[events]]
        target = "int.w[1]"
        action = "bias"
        value = 1.0
        start = 0.2
        [[events]]
        target = "int.z[2]"
        action = "bias"
        value = 5.0
        start = 0.4
        [[events]]
        target = "int.w[2]"
        action = "scale"
        value = 3.0
        [record]
        every = 2
        variables = ["int.z[1]", "int.z[2]", "int.x"]
        """),
    "every3": ("", """
        [record]
        every = 3
        variables = ["int.x", "int.u", "gain.y", "gain.k"]
        """),
    "stop_off_grid": ("", ""),
    # step control (ftcosim/master/stepcontrol.py): extrapolation, adaptive steps with
    # rollback, a component period, under both algorithms
    "extrapolation": ("extrapolation = 2", ""),
    "adaptive": ('step_control = "adaptive"\nextrapolation = 1\nmin_step = 0.025\n'
                 'max_step = 0.2\nrtol = 1e-3\natol = 1e-4', ""),
    "adaptive_jacobi": ('step_control = "adaptive"\nextrapolation = 1\nmin_step = 0.025\n'
                        'max_step = 0.2\nrtol = 1e-3\natol = 1e-4\nalgorithm = "jacobi"', ""),
}

#: The paper loop under step control (first fault window: 6 s at most).
STEP_CONTROL = {
    "paper_ffdsc_extrapolation": ["extrapolation = 1"],
    "paper_ffdsc_adaptive_gs": ['step_control = "adaptive"', "extrapolation = 1",
                                "min_step = 1.25e-4", "max_step = 8e-3"],
    "paper_ffdsc_adaptive_jacobi": ['step_control = "adaptive"', "extrapolation = 2",
                                    "min_step = 1.25e-4", "max_step = 8e-3",
                                    'algorithm = "jacobi"'],
    "paper_ffdsc_period_gs": ["[components.controller]", "period = 2e-3"],
    "paper_ffdsc_period_jacobi": ['algorithm = "jacobi"', "[components.plant]",
                                  "period = 3e-3"],
}

FAIL = """
[experiment]
stop = 1.0
step = 0.1

[components.src]
fmu = "{m}/Source.fmu"
[components.fail]
fmu = "{m}/Fail.fmu"
parameters = {{ mode = {mode}, fail_time = 0.75 }}

[connections]
"src.y" = "fail.u"

[record]
every = {every}
"""


def _child(cases: list[dict], out: str) -> None:
    """In the child process: run every case, write its files, report errors as JSON."""
    import ftcosim

    try:  # a pythonfmu FMU's library can abort the process at exit (process_exit.py)
        from ftcosim.master import end_worker
    except ImportError:  # a baseline from before it
        pass
    else:
        end_worker()
    report: dict[str, str | None] = {"__package__": str(Path(ftcosim.__file__).parent)}
    for case in cases:
        folder = Path(out) / case["name"]
        try:
            ftcosim.run(case["scenario"], out=folder, **case.get("kw", {}))
            report[case["name"]] = None
        except Exception as exc:  # noqa: BLE001 - compared between the two trees
            report[case["name"]] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(report))


def _tree_of(rev: str, dest: Path) -> Path:
    """``git archive`` of the ftcosim package (and the scenarios, campaigns and components
    its paper layer reads) at ``rev`` into ``dest``, read-only for git; ``dest/fmus`` links
    to the work tree's FMUs, so both sides run the same FMUs."""
    paths = [p for p in ("ftcosim", "scenarios", "campaigns", "components")
             if subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", f"{rev}:{p}"],
                               capture_output=True).returncode == 0]
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *paths],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    if not (dest / "fmus").exists():
        (dest / "fmus").symlink_to(ROOT / "fmus", target_is_directory=True)
    return dest


def _run_tree(tree: Path, cases: list[dict], out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    code = (f"import sys, json; sys.path.insert(0, {str(HERE)!r}); "
            f"import compare_before_after as c; "
            f"c._child(json.loads(sys.stdin.read()), {str(out)!r})")
    proc = subprocess.run([sys.executable, "-c", code], input=json.dumps(cases), text=True,
                          capture_output=True, env=env, cwd=str(out), timeout=3600)
    if proc.returncode != 0:
        raise SystemExit(f"runs with {tree} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def paper_cases(stop: float, tmp: Path) -> list[dict]:
    cases = []
    for stem in PAPER_STEMS:
        path = SCENARIOS / f"{stem}.toml"
        if path.is_file():
            cases.append({"name": f"{stem}_gs", "scenario": str(path), "kw": {"stop": stop}})
    for stem in ("paper", "paper_ffdsc", "paper_mb"):
        cases.append({"name": f"{stem}_jacobi", "scenario": str(SCENARIOS / f"{stem}.toml"),
                      "kw": {"stop": stop, "algorithm": "jacobi"}})
    for name, lines in STEP_CONTROL.items():
        path = tmp / f"{name}.toml"
        path.write_text(f'extends = "{SCENARIOS / "paper_ffdsc.toml"}"\n[experiment]\n'
                        + "\n".join(lines) + "\n")
        cases.append({"name": name, "scenario": str(path), "kw": {"stop": min(stop, 6.0)}})
    fmi3 = ROOT / "fmus" / "fmi3"
    if all((fmi3 / f"{n}.fmu").is_file() for n in ("Plant", "Actuator", "Controller",
                                                   "Reference")):
        text = [f'extends = "{SCENARIOS / "paper_base.toml"}"']
        for name in ("Reference", "Controller", "Actuator", "Plant"):
            text += [f"[components.{name.lower()}]", f'fmu = "{fmi3 / (name + ".fmu")}"']
        path = tmp / "paper_fmi3.toml"
        path.write_text("\n".join(text) + "\n")
        cases.append({"name": "paper_fmi3_gs", "scenario": str(path), "kw": {"stop": stop}})
    if (ROOT / "fmus" / "python" / "Plant.fmu").is_file():
        cases.append({"name": "paper_ffdsc_python", "scenario": str(SCENARIOS /
                                                                     "paper_ffdsc.toml"),
                      "kw": {"stop": min(stop, 2.0), "fmus": "python"}})
    return cases


def mock_cases(tmp: Path) -> list[dict]:
    sys.path.insert(0, str(ROOT / "tests"))
    from fixtures.mock_fmus import mock_dir
    from fixtures.scenarios import write_chain

    mocks = mock_dir()
    table = tmp / "w2.csv"
    table.write_text("time,w\n0,0\n0.35,1.5\n1,2\n")
    cases = []
    for name, (experiment, extra) in MOCK_EXTRAS.items():
        stop = 1.05 if name == "stop_off_grid" else 1.0
        path = write_chain(tmp, mocks, f"stop = {stop}\nstep = 0.1\n{experiment}",
                           textwrap.dedent(extra).replace("{table}", table.name),
                           f"mock_{name}.toml")
        cases.append({"name": f"mock_{name}", "scenario": str(path)})
    for mode in (1, 2, 3):
        for every in (1, 3):
            path = tmp / f"mock_fail{mode}_every{every}.toml"
            path.write_text(FAIL.format(m=mocks, mode=mode, every=every))
            cases.append({"name": path.stem, "scenario": str(path), "every": every})
    return cases


def _same_values(a: bytes, b: bytes) -> bool:
    """The two CSVs hold the same header and the same doubles, bit for bit."""
    import numpy as np

    la, lb = a.decode().splitlines(), b.decode().splitlines()
    if len(la) != len(lb) or la[:1] != lb[:1]:
        return False
    va = np.array([[float(x) for x in line.split(",")] for line in la[1:]])
    vb = np.array([[float(x) for x in line.split(",")] for line in lb[1:]])
    return va.shape == vb.shape and va.tobytes() == vb.tobytes()


def _compare(name: str, a: Path, b: Path, err_a: str | None, err_b: str | None,
             every: int) -> tuple[bool, str]:
    ca, cb = a / name, b / name
    csv_a = next(ca.glob("*.csv"), None)
    csv_b = next(cb.glob("*.csv"), None)
    if csv_a is None or csv_b is None:
        return csv_a is None and csv_b is None and err_a == err_b, \
            f"no CSV (before: {err_a}; after: {err_b})"
    ba, bb = csv_a.read_bytes(), csv_b.read_bytes()
    rows_a, rows_b = ba.count(b"\n") - 1, bb.count(b"\n") - 1
    if ba == bb and err_a == err_b:
        return True, f"identical ({rows_a} rows, {len(ba)} bytes)"
    if err_a == err_b and _same_values(ba, bb):
        # the number format changed (%.17g -> repr), not a value: every double equal
        return True, (f"identical values ({rows_a} rows, every double bit for bit; "
                      f"text {len(ba)} -> {len(bb)} bytes)")
    if err_a is not None and err_b is not None and every > 1 and bb.startswith(ba):
        extra = bb[len(ba):].decode().strip()
        if rows_b == rows_a + 1 and err_a == err_b:
            return True, (f"identical {rows_a} rows; after adds the last good step "
                          f"(issue 11): {extra[:60]}")
        if rows_b <= rows_a + 1 and "non-finite" in err_a and "non-finite" in err_b:
            # A record-only output is now read (and checked) at every step, not only at
            # record points: the NaN is reported at its own step.
            return True, (f"same rows up to the failure; NaN reported at its step: "
                          f"{err_b!r} (before: at the next record point: {err_a!r})")
    detail = f"before {rows_a} rows / {len(ba)} B, after {rows_b} rows / {len(bb)} B"
    if err_a != err_b:
        detail += f"; errors differ: {err_a!r} vs {err_b!r}"
    return False, "DIFFERENT: " + detail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD", help="git revision (default HEAD)")
    parser.add_argument("--baseline-dir", type=Path,
                        help="a folder holding the baseline ftcosim/ package instead")
    parser.add_argument("--stop", type=float, default=20.0, help="paper runs' stop [s]")
    parser.add_argument("--only", choices=["paper", "mock"], help="one group of cases")
    parser.add_argument("--out", type=Path,
                        default=ROOT / "out" / "benchmarks" / "compare_before_after.md")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ftcosim-compare-") as tmp_name:
        tmp = Path(tmp_name)
        if args.baseline_dir:
            before_tree = args.baseline_dir.resolve()
            label = str(before_tree)
        else:
            (tmp / "before_tree").mkdir()
            before_tree = _tree_of(args.baseline, tmp / "before_tree")
            label = f"git {args.baseline}"
        cases = []
        if args.only in (None, "paper"):
            cases += paper_cases(args.stop, tmp)
        if args.only in (None, "mock"):
            cases += mock_cases(tmp)
        results = {}
        for side, tree in (("before", before_tree), ("after", ROOT)):
            (tmp / side).mkdir()
            print(f"running {len(cases)} cases with {side} ({tree}) ...", file=sys.stderr,
                  flush=True)
            results[side] = _run_tree(tree, cases, tmp / side)
            used = Path(results[side]["__package__"])
            if used != (tree / "ftcosim").resolve():
                raise SystemExit(f"{side}: ran {used}, not the package of {tree}")
        lines = ["# Results before and after", "",
                 f"Baseline: {label}; after: the work tree ({ROOT}). Paper runs: "
                 f"{args.stop:g} s. CSVs compared byte for byte, else value for value (every "
                 f"double bit for bit: the number format changed with 'repr').", "",
                 "| case | same | detail |", "|---|:---:|---|"]
        bad = 0
        for case in cases:
            name = case["name"]
            ok, detail = _compare(name, tmp / "before", tmp / "after",
                                  results["before"][name], results["after"][name],
                                  case.get("every", 1))
            bad += not ok
            lines.append(f"| {name} | {'yes' if ok else '**NO**'} | {detail} |")
    lines += ["", f"**{len(cases) - bad} of {len(cases)} cases identical**" +
              ("" if not bad else f"; {bad} differ")]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
