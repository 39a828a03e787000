"""Fuzz: random mutations of the shipped inputs never end in a traceback (issue 11, point 5).

Mutations (byte flips, truncations, deleted, duplicated and swapped lines, swapped values,
wrong types, huge, negative and NaN numbers, unknown keys) of the shipped scenarios, the
campaign files, an SSP archive exported from the paper scenario (its zip bytes and its
SystemStructure.ssd), a native FMU (its zip bytes and its modelDescription.xml) and a
result CSV with its JSON, fed to ``check``, ``run``, ``info``, ``plot`` and ``campaign``.
Every case must exit 0, 1 or 2, print no traceback, and say each problem on one line with
the ``ftcosim:`` prefix.

Bounded: a fixed seed, a few hundred cases run in this process through
:func:`ftcosim.cli.main` (a subprocess each would cost a second of start-up per case), and a
handful again through the real ``ftcosim`` entry point in subprocesses. A mutated input
that asks for a run of more than MAX_STEPS steps is checked instead of run: the fuzz is
about inputs, not long runs. Mutated FMUs are checked and listed, never instantiated: an
FMU binary run against an edited model description has undefined behaviour in FMI, which
no importer can guard against.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import traceback
import warnings
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from fixtures.hermetic import paper_tree

from ftcosim.cli import main
from ftcosim.master.scenario import load_scenario

#: Fixed, so that every run tries the same cases; FTCOSIM_FUZZ_SEED explores others.
SEED = int(os.environ.get("FTCOSIM_FUZZ_SEED", "20240611"))
#: Cases per kind of input (about 300 in all).
CASES = {"scenario": 110, "campaign": 30, "ssp": 60, "fmu": 60, "plot": 40}
MAX_STEPS = 200
#: How each stderr line may begin: errors and warnings of ftcosim, and the partial-results
#: note of a failed run. Anything else (a traceback, a message continued on a second line)
#: is a finding.
PREFIXES = ("ftcosim: error: ", "ftcosim: warning: ", "ftcosim: partial results in ")
LOG_LINE = re.compile(r"^(DEBUG|INFO|WARNING|ERROR|CRITICAL) ftcosim[.\w]*: ")
#: Replacement values: wrong types, huge, negative, NaN and infinite numbers, past 32 bits.
TOML_VALUES = ["-1.0", "0", "0.0", "1e308", "-1e308", "nan", "inf", "-inf", "1e-300",
               "9223372036854775807", "-9223372036854775808", "2147483648", "-2147483649",
               "9", "4", "true", "false", '"x"', '"pd"', '"ffdsc"', "[]", "[1, 2, 3]",
               "[[1.0]]", "{}", "{ a = 1 }", '"../fmus/Nope.fmu"', '"' + "a" * 300 + '"',
               "0.5", "-0.0", "1979-05-27", '""', '"plant.q"']
XML_VALUES = ["", "-1.0", "nan", "inf", "1e308", "abc", "2147483648", "0", "1.0", "3.0",
              "true", "plant", "q[9]", "../x.fmu", "-", " ", "\u00e9", "1e-300"]
CSV_VALUES = ["", "abc", "nan", "inf", "1e999", "-1e308", '"x"', "1,2", "0x10"]


# ---- mutations -------------------------------------------------------------------------------

def _flip(rng: random.Random, data: bytes) -> bytes:
    if not data:
        return b"\xff"
    out = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        out[rng.randrange(len(out))] ^= rng.randint(1, 255)
    return bytes(out)


def _lines_op(rng: random.Random, text: str) -> str:
    lines = text.split("\n")
    if len(lines) < 2:
        return text + "\n" + text
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.choice(("delete", "duplicate", "swap"))
    if op == "delete":
        del lines[i]
    elif op == "duplicate":
        lines.insert(j, lines[i])
    else:
        lines[i], lines[j] = lines[j], lines[i]
    return "\n".join(lines)


_TOML_VALUE = re.compile(r"(?m)^(\s*[\w\"\[\]. -]+?\s*=\s*)(.+?)\s*$")
_XML_VALUE = re.compile(r'(\w+)="([^"]*)"')


def _toml_op(rng: random.Random, text: str) -> str:
    matches = list(_TOML_VALUE.finditer(text))
    op = rng.choice(("value", "value", "swap", "unknown key", "rename key", "quote"))
    if op == "unknown key" or not matches:
        headers = [m.end() for m in re.finditer(r"(?m)^\[.*\]$", text)] or [0]
        at = rng.choice(headers)
        return text[:at] + f"\n{rng.choice(['stpo', 'nope', 'fmu2', 'every'])} = " \
            f"{rng.choice(TOML_VALUES)}" + text[at:]
    m = rng.choice(matches)
    if op == "value":
        new = m.group(1) + rng.choice(TOML_VALUES)
    elif op == "swap":
        other = rng.choice(matches)
        new = m.group(1) + other.group(2)
    elif op == "rename key":
        key = m.group(1)
        cut = rng.randrange(max(1, len(key.rstrip(" ="))))
        new = key[:cut] + rng.choice("xq_") + key[cut:] + m.group(2)
    else:  # a number as a string, a string as a bare word
        value = m.group(2)
        new = m.group(1) + (value.strip('"') if value.startswith('"') else f'"{value}"')
    return text[:m.start()] + new + text[m.end():]


def _xml_op(rng: random.Random, text: str) -> str:
    matches = list(_XML_VALUE.finditer(text))
    if not matches or rng.random() < 0.3:
        return _lines_op(rng, text)
    m = rng.choice(matches)
    if rng.random() < 0.2:  # an attribute renamed (unknown, or a required one gone)
        return text[:m.start()] + "x" + text[m.start():]
    value = rng.choice(XML_VALUES + [n.group(2) for n in rng.sample(matches, 1)])
    return text[:m.start(2)] + value + text[m.end(2):]


def _csv_op(rng: random.Random, text: str) -> str:
    lines = text.split("\n")
    i = rng.randrange(len(lines))
    cells = lines[i].split(",")
    op = rng.choice(("cell", "drop cell", "lines"))
    if op == "cell":
        cells[rng.randrange(len(cells))] = rng.choice(CSV_VALUES)
    elif op == "drop cell" and len(cells) > 1:
        del cells[rng.randrange(len(cells))]
    else:
        return _lines_op(rng, text)
    lines[i] = ",".join(cells)
    return "\n".join(lines)


def mutate_text(rng: random.Random, data: bytes, structured: Callable[[random.Random, str],
                                                                      str]) -> bytes:
    """One to three mutations: bytes (flips, truncation) or text (lines, values, keys)."""
    for _ in range(rng.choice((1, 1, 2, 3))):
        kind = rng.random()
        if kind < 0.15:
            data = _flip(rng, data)
        elif kind < 0.25:
            data = data[:rng.randrange(len(data) + 1)]
        else:
            text = data.decode("utf-8", "replace")
            text = structured(rng, text) if rng.random() < 0.7 else _lines_op(rng, text)
            data = text.encode("utf-8")
    return data


def mutate_json(rng: random.Random, data: bytes) -> bytes:
    if rng.random() < 0.4:
        return mutate_text(rng, data, lambda r, t: _lines_op(r, t))
    meta = json.loads(data)
    wrong = rng.choice([[1], {"plant": 5}, {"plant": {"path": 7}}, None, "x",
                        {"plant": {"path": "/nonexistent/Plant.fmu"}}])
    key = rng.choice(["fmus", "fmus", "scenario", "status"])
    meta[key] = wrong
    if rng.random() < 0.2:
        meta = [meta]
    return json.dumps(meta).encode()


def rezip(src: Path, dest: Path, member: str, content: bytes) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as z:
        for info in zin.infolist():
            z.writestr(info, content if info.filename == member else zin.read(info))


# ---- running ---------------------------------------------------------------------------------

@dataclass
class Case:
    kind: str
    argv: list[str]
    code: int | str = "?"
    out: str = ""
    err: str = ""
    warned: list[str] = field(default_factory=list)

    def problems(self) -> list[str]:
        found = []
        if self.code not in (0, 1, 2):
            found.append(f"exit {self.code}")
        if "Traceback" in self.err or "Traceback" in self.out:
            found.append("traceback")
        lines = [line for line in self.err.splitlines() if line.strip()]
        stray = [line for line in lines if not line.startswith(PREFIXES)
                 and not LOG_LINE.match(line)]
        if stray:
            found.append(f"unprefixed stderr line {stray[0][:160]!r}")
        if self.code in (1, 2) and not any(line.startswith("ftcosim: error: ")
                                           for line in lines):
            found.append(f"exit {self.code} without an error line")
        if self.warned:
            found.append(f"Python warning {self.warned[0][:160]!r}")
        return found


def invoke(argv: list[str]) -> Case:
    case = Case("", argv)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            case.code = main(argv)
        except SystemExit as exc:  # argparse
            case.code = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # noqa: BLE001 - what main let through is the finding
            case.code = "exception"
            err.write(traceback.format_exc())
    case.out, case.err = out.getvalue(), err.getvalue()
    case.warned = [f"{w.category.__name__}: {w.message}" for w in caught]
    return case


def steps_of(path: Path, **overrides: object) -> int:
    """Steps the run of ``path`` would take; 0 when it does not load (main says why)."""
    try:
        scenario = load_scenario(path, **overrides)
    except Exception:  # noqa: BLE001 - main meets it too, and says what it is
        return 0
    exp = scenario.experiment
    return int(min((exp.stop - exp.start) / exp.step, 1e18))


def campaign_steps(path: Path) -> int:
    from ftcosim.campaign.campaign import load_campaign

    try:
        c = load_campaign(path)
    except Exception:  # noqa: BLE001 - main meets it too, and says what it is
        return 0
    return steps_of(c.scenario, stop=c.experiment.get("stop"), step=c.experiment.get("step"))


# ---- the inputs ------------------------------------------------------------------------------

@dataclass
class Tree:
    root: Path
    scenarios: Path
    campaigns: Path
    ssp: Path
    fmu: Path
    csv: Path


@pytest.fixture(scope="module")
def tree(native_fmus, tmp_path_factory: pytest.TempPathFactory) -> Tree:
    root = tmp_path_factory.mktemp("fuzz")
    (root / "tmp").mkdir()
    scenarios = paper_tree(root, native_fmus)
    campaigns = root / "campaigns"
    campaigns.mkdir()
    for src in sorted((Path(__file__).parents[1] / "campaigns").glob("*.toml")):
        text = src.read_text(encoding="utf-8")
        # Runs of 20 steps: the stop each campaign sets, or one added before the first
        # table (top-level keys must come first in TOML).
        if re.search(r"(?m)^\[experiment\]$", text):
            text = re.sub(r"(?m)^\[experiment\]\n(stop = .*\n)?", "[experiment]\n"
                          "stop = 0.02\n", text)
        else:
            first = re.search(r"(?m)^\[", text).start()
            text = text[:first] + "[experiment]\nstop = 0.02\n\n" + text[first:]
        (campaigns / src.name).write_text(text, encoding="utf-8")
    ssp = root / "paper.ssp"
    with pytest.MonkeyPatch.context() as mp:
        # Archives are extracted to temporary folders (removed at exit): keep them here.
        mp.setattr(tempfile, "tempdir", str(root / "tmp"))
        case = invoke(["export-ssp", str(scenarios / "paper.toml"), "-o", str(ssp)])
        assert case.code == 0, case.err
        case = invoke(["run", str(scenarios / "paper.toml"), "--stop", "0.01", "--out",
                       str(root / "res")])
        assert case.code == 0, case.err
    return Tree(root, scenarios, campaigns, ssp, root / "fmus" / "Plant.fmu",
                root / "res" / "paper.csv")


def scenario_case(rng: random.Random, tree: Tree, i: int) -> list[str]:
    src = rng.choice(sorted(tree.scenarios.glob("[!f]*.toml")) + [tree.scenarios /
                                                                  "fault_free.toml"])
    path = tree.scenarios / f"fuzz_{i}.toml"  # beside the others: extends and paths hold
    targets = ["plant.m1", "plant.m2", "controller.mode", "controller.ft_p", "nope.x",
               "plant", "actuator.fault[1].D[1]", "actuator.fault[1].start", "plant.q0",
               "controller.paper_eq50", "events[1].value", "reference.amplitude"]
    sets = [f"--set={rng.choice(targets)}={rng.choice(TOML_VALUES)}"
            for _ in range(rng.choice((0, 1, 1, 2)))]
    # A third of the cases mutate the command line only: values that the file's schema
    # would have refused reach the FMUs' value checks, and some runs.
    data = src.read_bytes()
    path.write_bytes(data if sets and rng.random() < 0.33 else mutate_text(rng, data, _toml_op))
    if (rng.random() < 0.4 and not sets) or steps_of(path, stop=0.01) > MAX_STEPS:
        return ["check", str(path)]
    return ["run", str(path), "--stop", "0.01", "--out", str(tree.root / "out" / str(i)),
            *sets]


def campaign_case(rng: random.Random, tree: Tree, i: int) -> list[str]:
    src = rng.choice(sorted(tree.campaigns.glob("[!f]*.toml")) + [tree.campaigns /
                                                                  "fault_severity.toml"])
    path = tree.campaigns / f"fuzz_{i}.toml"
    path.write_bytes(mutate_text(rng, src.read_bytes(), _toml_op))
    if campaign_steps(path) > MAX_STEPS:
        return ["check", str(tree.scenarios / "paper.toml")]  # the campaign only loads
    return ["campaign", str(path), "--limit", "1", "--workers", "0", "--quiet", "--out",
            str(tree.root / "camp" / str(i))]


def ssp_case(rng: random.Random, tree: Tree, i: int) -> list[str]:
    path = tree.root / "ssp" / f"fuzz_{i}.ssp"
    path.parent.mkdir(exist_ok=True)
    if rng.random() < 0.3:
        path.write_bytes(_flip(rng, tree.ssp.read_bytes()))
    else:
        with zipfile.ZipFile(tree.ssp) as z:
            ssd = z.read("SystemStructure.ssd")
        rezip(tree.ssp, path, "SystemStructure.ssd", mutate_text(rng, ssd, _xml_op))
    if rng.random() < 0.5 or steps_of(path, stop=0.01) > MAX_STEPS:
        return ["check", str(path)]
    return ["run", str(path), "--stop", "0.01", "--out", str(tree.root / "out" / str(i))]


def fmu_case(rng: random.Random, tree: Tree, i: int) -> list[str]:
    path = tree.root / "fmu" / f"fuzz_{i}.fmu"
    path.parent.mkdir(exist_ok=True)
    if rng.random() < 0.3:
        path.write_bytes(_flip(rng, tree.fmu.read_bytes()))
    else:
        with zipfile.ZipFile(tree.fmu) as z:
            md = z.read("modelDescription.xml")
        rezip(tree.fmu, path, "modelDescription.xml", mutate_text(rng, md, _xml_op))
    if rng.random() < 0.5:
        return ["info", str(path)]
    return ["check", str(tree.scenarios / "paper.toml"), "--fmu", f"plant={path}"]


def plot_case(rng: random.Random, tree: Tree, i: int) -> list[str]:
    folder = tree.root / "plots" / str(i)
    folder.mkdir(parents=True)
    csv, meta = folder / "r.csv", folder / "r.json"
    data = tree.csv.read_bytes()
    meta_data = tree.csv.with_suffix(".json").read_bytes()
    which = rng.random()
    if which < 0.6:
        data = mutate_text(rng, data, _csv_op)
    if which > 0.4:
        meta_data = mutate_json(rng, meta_data)
    csv.write_bytes(data)
    if rng.random() < 0.9:
        meta.write_bytes(meta_data)
    names = rng.sample(["plant.q[1]", "controller.e1[1]", "time", "nope", "plant.q[2]"],
                       rng.randint(1, 2))
    return ["plot", str(csv), *names, "--png", str(folder / "r.png")]


MAKERS = {"scenario": scenario_case, "campaign": campaign_case, "ssp": ssp_case,
          "fmu": fmu_case, "plot": plot_case}


@pytest.fixture(scope="module")
def fuzzed(tree: Tree) -> list[Case]:
    rng = random.Random(SEED)
    kinds = [k for k, n in CASES.items() for _ in range(n)]
    rng.shuffle(kinds)
    cases = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tempfile, "tempdir", str(tree.root / "tmp"))
        mp.chdir(tree.root)
        for i, kind in enumerate(kinds):
            argv = MAKERS[kind](rng, tree, i)
            case = invoke(argv)
            case.kind = kind
            cases.append(case)
    return cases


def test_no_input_gives_a_traceback_or_a_bad_exit_code(fuzzed: list[Case]) -> None:
    bad = [(c.kind, c.argv, p, c.err[-600:]) for c in fuzzed if (p := c.problems())]
    codes = Counter(c.code for c in fuzzed)
    by_kind = {k: Counter(c.code for c in fuzzed if c.kind == k) for k in CASES}
    print(f"\nfuzz: {len(fuzzed)} cases, exit codes {dict(codes)}, by input {by_kind}, "
          f"{len(bad)} with problems")
    assert not bad, "\n".join(repr(b) for b in bad[:40])
    # Not vacuous: the mutations reach both sides of the validation.
    assert len(fuzzed) == sum(CASES.values())
    assert codes[2] >= 100 and codes[0] >= 20, codes
    for kind, counts in by_kind.items():
        assert counts[2] > 0, (kind, counts)


def test_every_error_names_its_input(fuzzed: list[Case]) -> None:
    """An error of a mutated file names that file (or the FMU, scenario, CSV it reads)."""
    unnamed = []
    for c in fuzzed:
        errors = [line for line in c.err.splitlines() if line.startswith("ftcosim: error: ")]
        names = {Path(a).name for a in c.argv if a.endswith((".toml", ".ssp", ".fmu", ".csv"))}
        names |= {Path(a.partition("=")[2]).name for a in c.argv if a.startswith("plant=")}
        if c.argv[0] == "campaign":  # the scenario it derives (OUT/scenario.toml)
            names.add("scenario.toml")
        for line in errors:
            if line.startswith(("ftcosim: error: --set ", "ftcosim: error: --fmu ")):
                continue  # the command line is the input there
            if not any(n in line for n in names) and "component '" not in line:
                unnamed.append((c.argv, line))
    assert not unnamed, "\n".join(repr(u) for u in unnamed[:30])


def test_the_entry_point_agrees_with_main(fuzzed: list[Case], tree: Tree) -> None:
    """A few cases again through the installed ``ftcosim`` script, in subprocesses."""
    script = Path(sys.executable).with_name("ftcosim")
    assert script.is_file(), script
    picked: dict[tuple[str, int | str], Case] = {}
    for c in fuzzed:  # one case of each input kind and exit code, up to six
        if c.argv[0] != "campaign" and (c.kind, c.code) not in picked and len(picked) < 6:
            picked[(c.kind, c.code)] = c
    assert len(picked) >= 4, sorted(picked)
    env = {**os.environ, "TMPDIR": str(tree.root / "tmp")}
    for c in picked.values():
        argv = [a.replace("/out/", "/out_sub/") for a in c.argv]
        # The bound is against a hang only; a case takes about a second.
        proc = subprocess.run([str(script), *argv], capture_output=True, text=True,
                              timeout=300, env=env, cwd=tree.root)
        sub = Case(c.kind, argv, proc.returncode, proc.stdout, proc.stderr)
        assert sub.problems() == [], (argv, sub.problems(), proc.stderr[-600:])
        assert sub.code == c.code, (argv, proc.stderr[-600:], c.err[-600:])
