"""``ftcosim export-fmu``: a scenario's closed loop as one FMI 3.0 Co-Simulation FMU.

Built with FMPy 0.3.32's container FMU (``fmpy.container_fmu``): the component FMUs go
into ``resources/``, their wiring into ``resources/container.json``, and FMPy's native
``container_fmu`` binary (no Python: the C library only) runs them. The container's own
variables are

* ``time`` (value reference 0, the binary's convention), then
* one **parameter** per setting of the scenario (``plant.paper_eq50``, ...), its start
  value the scenario's, set into the component at instantiation;
* the **inputs**: by default every input a signal source drives (the disturbances of the
  paper loop, ``plant.tau_ext[i]``), start value the source at t0; or ``--input``;
  with ``signals_inside`` the sources are a native Signals FMU inside instead;
* the **outputs**: by default the scenario's ``[record] variables`` (else every output of
  every component), or ``--expose``.

What the container does in one step (FMPy's ``container-fmu/src/lib.rs``): every
component steps from the same time ``t0 + n h`` (``parallelDoStep`` only spreads the
calls over threads), then the connections are copied *once, in the order of the
configuration*: read the source's outputs, set the destination's inputs. The exporter
writes them in the order of the direct-feedthrough graph (producers of a feedthrough
input before the consumer's outputs are read), so every copied value is the one computed
from the inputs just set: that is our Jacobi with its feedthrough refresh, and
``tests/test_export_fmu.py`` shows the two equal. At ``fmi3ExitInitializationMode`` the
container copies the connections once, the same way, before the components leave
initialisation.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ftcosim.master.errors import ScenarioError
from ftcosim.master.overrides import parse_sets, parse_swaps
from ftcosim.master.scenario import load_scenario

__all__ = ["ContainerReport", "export_fmu", "register"]

#: FMI 2 / FMI 3 type names -> the type names of container.json.
_TYPES = {"Real": "Float64", "Float64": "Float64", "Integer": "Int32", "Int32": "Int32",
          "Boolean": "Boolean", "Int64": "Int64"}


@dataclass
class ContainerReport:
    """What :func:`export_fmu` wrote."""

    path: Path
    components: list[str]
    connections: int
    parameters: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _ctype(var: Any, fmi2: bool) -> str:
    if var.type == "Enumeration":  # FMI 2 through fmi2SetInteger, FMI 3 through Int64
        return "Int32" if fmi2 else "Int64"
    if var.type not in _TYPES:
        raise ScenarioError(f"{var.name}: {var.type} variables cannot go through the "
                            "container (Float64, Int32, Int64, Boolean only)")
    return _TYPES[var.type]


def _ordered(connections: list[tuple[Any, Any]], feedthrough: dict[str, dict[str, set[str]]]
             ) -> list[tuple[Any, Any]]:
    """The connections in the order the container must copy them: a connection out of
    ``c.y`` after every connection into an input ``y`` depends on directly."""
    into: dict[tuple[str, str], list[int]] = {}
    for i, (_src, dst) in enumerate(connections):
        into.setdefault((dst.component, dst.var.name), []).append(i)
    done: list[int] = []
    state: dict[int, int] = {}

    def visit(i: int, path: list[str]) -> None:
        if state.get(i) == 2:
            return
        src = connections[i][0]
        if state.get(i) == 1:
            raise ScenarioError("algebraic loop through direct feedthrough: "
                                + " -> ".join(path + [f"{src.component}.{src.var.name}"])
                                + " (the container copies each connection once per step)")
        state[i] = 1
        for u in sorted(feedthrough.get(src.component, {}).get(src.var.name, ())):
            for j in into.get((src.component, u), ()):
                visit(j, path + [f"{src.component}.{src.var.name}"])
        state[i] = 2
        done.append(i)

    for i in range(len(connections)):
        visit(i, [])
    return [connections[i] for i in done]


def _start_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def export_fmu(scenario: str | Path, out: str | Path, *, sets: dict[str, Any] | None = None,
               swap: dict[str, str | Path] | None = None, expose: list[str] | None = None,
               inputs: list[str] | None = None, signals_inside: bool = False,
               parallel: bool = False) -> ContainerReport:
    """Write ``scenario`` (TOML or SSP) as the FMI 3.0 Co-Simulation FMU ``out``.

    ``expose``: outputs of components to make outputs of the container (``plant.q``: the
    vector shorthand is expanded); ``inputs``: inputs of components to make inputs of it
    (unconnected ones only). ``signals_inside``: the signal sources become a native
    Signals FMU inside the container instead of inputs. Raises ScenarioError.
    """
    import attrs
    from fmpy import read_model_description
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, Unknown
    from fmpy.validation import validate_fmu

    from ftcosim.master.validate import check

    sc = load_scenario(scenario, sets=sets, swap=swap)
    wiring = check(sc)
    exp = sc.experiment
    out = Path(out)
    report = ContainerReport(out, list(sc.components), 0)
    report.notes.append(f"the container steps Jacobi with the feedthrough order (the "
                        f"scenario says {exp.algorithm}), fixed step {exp.step!r} s")
    connected_in = {(d.component, d.var.name) for _s, d in wiring.connections}

    with tempfile.TemporaryDirectory(prefix="ftcosim-container-") as tmp:
        tmpdir = Path(tmp)
        files = _copies(sc, tmpdir / "fmus")
        pairs = [(s.component, s.var.name, d.component, d.var.name)
                 for s, d in _ordered(wiring.connections, wiring.feedthrough)]
        signal_inputs = [(port, source) for port, source in wiring.signals]
        if signals_inside and signal_inputs:
            sig = _signals_inside(sc, signal_inputs, files, tmpdir / "fmus")
            # Signals first: a source has no inputs, so the order of its copies is free.
            pairs = [(sig, p.name, p.component, p.var.name) for p, _ in signal_inputs] + pairs
            report.components.append(sig)
            signal_inputs = []

        mds = {name: read_model_description(str(f)) for name, f in files.items()}
        comps = {name: Component(name=name, filename=files[name], modelDescription=mds[name])
                 for name in files}
        var = {name: {v.name: v for v in md.modelVariables} for name, md in mds.items()}
        fmi2 = {name: md.fmiVersion.startswith("2.") for name, md in mds.items()}

        def cvar(comp: str, name: str) -> Any:
            v = var[comp][name]
            return attrs.evolve(v, type=_ctype(v, fmi2[comp]))

        connections = [Connection(comps[a], [cvar(a, x)], comps[b], [cvar(b, y)])
                       for a, x, b, y in pairs]
        report.connections = len(connections)

        own = _Variables(var, fmi2, comps)
        for comp, settings in wiring.settings.items():
            for sv, value in settings:
                if sv.causality == "parameter":
                    own.add(comp, sv.name, "parameter", value)
                    report.parameters.append(f"{comp}.{sv.name}")
                else:
                    report.notes.append(f"{comp}.{sv.name} = {value}: a start value of an "
                                        "input, set inside the container only")
        for comp, vname, start in _chosen_inputs(inputs, signal_inputs, var, sc, connected_in):
            own.add(comp, vname, "input", start)
            report.inputs.append(f"{comp}.{vname}")
        wanted = expose if expose is not None else (sc.record.variables or [
            f"{c}.{v.name}" for c in sc.components for v in mds[c].modelVariables
            if v.causality == "output"])
        for item in wanted:
            for comp, vname in _expand(item, var, ("output",), sc.components):
                if f"{comp}.{vname}" not in report.outputs:
                    own.add(comp, vname, "output")
                    report.outputs.append(f"{comp}.{vname}")
        mappings = own.mappings
        own = own.variables

        md = ModelDescription(
            fmiVersion="3.0", modelName=f"{sc.path.stem} (ftcosim export-fmu)",
            description=(str(sc.resolved.get("description") or sc.path.stem)
                         + f": {', '.join(report.components)} as one FMU"),
            instantiationToken="{" + _token(files, pairs, own) + "}",
            generationTool="ftcosim export-fmu (FMPy 0.3.32 container_fmu)",
            defaultExperiment=DefaultExperiment(startTime=repr(exp.start),
                                                stopTime=repr(exp.stop),
                                                stepSize=repr(exp.step)),
            coSimulation=CoSimulation(fixedInternalStepSize=exp.step,
                                      canHandleVariableCommunicationStepSize=True),
            modelVariables=own)
        md.coSimulation.modelIdentifier = "container_fmu"
        md.variableNamingConvention = "structured"
        for v in own:
            if v.causality == "output":
                md.outputs.append(Unknown(variable=v))
                md.initialUnknowns.append(Unknown(variable=v))
        config = Configuration(parallelDoStep=parallel, modelDescription=md,
                               components=list(comps.values()), connections=connections,
                               variableMappings=mappings)
        build = tmpdir / "build"
        build.mkdir()
        made = tmpdir / "Loop.fmu"
        create_container_fmu(config, build, made)
        out.parent.mkdir(parents=True, exist_ok=True)
        _without_stray_zip(made, out)
    problems = validate_fmu(str(out))
    if problems:
        raise ScenarioError([f"{out.name}: fmpy.validation: {p}" for p in problems])
    return report


class _Variables:
    """The container's variables (``time`` first, value reference 0) and their mappings."""

    def __init__(self, var: dict[str, dict[str, Any]], fmi2: dict[str, bool],
                 comps: dict[str, Any]) -> None:
        from fmpy.model_description import ModelVariable

        self.var, self.fmi2, self.comps = var, fmi2, comps
        self.variables: list[Any] = [ModelVariable(
            name="time", type="Float64", causality="independent", variability="continuous",
            description="Simulation time")]
        self.mappings: dict[Any, list[tuple[Any, Any]]] = {}

    def add(self, comp: str, vname: str, causality: str, start: Any = None) -> None:
        from fmpy.model_description import ModelVariable

        v = self.var[comp][vname]
        kind = _ctype(v, self.fmi2[comp])
        if causality == "parameter":
            variability = "fixed" if v.variability in ("fixed", "constant") else "tunable"
        else:
            variability = "continuous" if kind == "Float64" else "discrete"
        unit = getattr(v, "unit", None) or (v.declaredType.unit if v.declaredType is not None
                                             and kind == "Float64" else None)
        # No UnitDefinitions in the container's model description: the unit goes into the
        # description text instead.
        text = f"{v.description or ''} [{unit}]".strip() if unit else v.description
        mv = ModelVariable(name=f"{comp}.{vname}", type=kind, causality=causality,
                           variability=variability, description=text,
                           start=None if start is None else _start_text(start))
        self.variables.append(mv)
        self.mappings[mv] = [(self.comps[comp], v)]


def _chosen_inputs(inputs: list[str] | None, signal_inputs: list[tuple[Any, Any]],
                   var: dict[str, dict[str, Any]], sc: Any,
                   connected_in: set[tuple[str, str]]) -> list[tuple[str, str, Any]]:
    """(component, input, start): the signal-driven ones (start: the source at t0), then
    those asked for (start: the FMU's)."""
    chosen = [(p.component, p.var.name, source(sc.experiment.start))
              for p, source in signal_inputs]
    for item in inputs or []:
        for comp, vname in _expand(item, var, ("input",), sc.components):
            if (comp, vname) in connected_in:
                raise ScenarioError(f"--input {item}: {comp}.{vname} is connected inside "
                                    "the loop")
            if all((comp, vname) != (c, n) for c, n, _ in chosen):
                start = var[comp][vname].start
                chosen.append((comp, vname, 0.0 if start is None else start))
    return chosen


def _copies(sc: Any, folder: Path) -> dict[str, Path]:
    """Each component's FMU copied into ``folder`` as ``<stem>.fmu`` (the container
    unpacks it to ``resources/<stem>``): one copy per file, ``_2`` on a name clash."""
    folder.mkdir(exist_ok=True)
    stems: dict[Path, str] = {}
    files: dict[str, Path] = {}
    for name, spec in sc.components.items():
        path = spec.fmu.resolve()
        if path not in stems:
            n = 1
            while (path.stem if n == 1 else f"{path.stem}_{n}") in stems.values():
                n += 1
            stems[path] = path.stem if n == 1 else f"{path.stem}_{n}"
            shutil.copyfile(path, folder / f"{stems[path]}.fmu")
        files[name] = folder / f"{stems[path]}.fmu"
    return files


def _signals_inside(sc: Any, signal_inputs: list[tuple[Any, Any]], files: dict[str, Path],
                    folder: Path) -> str:
    """Build the native Signals FMU of the scenario's sources into ``files``; its name."""
    from ftcosim.fmubuild.nativesignals import build_native_signals_fmu
    from ftcosim.fmubuild.sourcefmu import SignalOutput, source_spec

    sig = "signals"
    while sig in sc.components:
        sig += "_"
    outs = []
    for port, source in signal_inputs:
        kind, params = source_spec(source)
        outs.append(SignalOutput(port.name, getattr(port.var, "unit", None), kind, params))
    exp = sc.experiment
    files[sig] = build_native_signals_fmu(outs, folder / "Signals.fmu", scenario=sc.path.name,
                                          experiment=(exp.start, exp.stop, exp.step))
    return sig


def _expand(item: str, var: dict[str, dict[str, Any]], causalities: tuple[str, ...],
            components: Any) -> list[tuple[str, str]]:
    comp, _, name = item.partition(".")
    if comp not in var:
        raise ScenarioError(f"{item}: no component '{comp}' (components: "
                            f"{', '.join(components)})")
    if name in var[comp]:
        found = [name]
    else:
        found = [n for n in var[comp] if n.startswith(name + "[")]
    found = [n for n in found if var[comp][n].causality in causalities]
    if not found:
        raise ScenarioError(f"{item}: component '{comp}' has no {'/'.join(causalities)} "
                            f"named {name!r}")
    return [(comp, n) for n in found]


def _token(files: dict[str, Path], pairs: list[tuple], own: list[Any]) -> str:
    import hashlib
    import uuid

    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + files[name].read_bytes())
    digest.update(repr(pairs).encode())
    digest.update(repr([(v.name, v.causality, v.start) for v in own]).encode())
    return str(uuid.uuid5(uuid.UUID("0b6f7a52-3c1d-4e8f-9a2b-5c6d7e8f9a0b"), digest.hexdigest()))


def _without_stray_zip(made: Path, out: Path) -> None:
    """Copy the container FMU without the ``Container.zip`` that fmpy's
    ``shutil.make_archive`` puts into the folder it is zipping (a copy of itself)."""
    with zipfile.ZipFile(made) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in sorted(zin.infolist(), key=lambda i: i.filename):
            if info.filename in ("Container.zip", "Container.fmu") or info.is_dir():
                continue
            data = zin.read(info)
            info.date_time = (1980, 1, 1, 0, 0, 0)
            zout.writestr(info, data, zipfile.ZIP_DEFLATED)


# -- command line --------------------------------------------------------------------
_EXAMPLES = """examples:
  ftcosim export-fmu scenarios/paper_ffdsc.toml -o out/Loop.fmu
  ftcosim export-fmu scenarios/paper.toml -o out/Loop.fmu --expose plant.q \\
      --expose controller.e1 --input plant.tau_ext
  ftcosim export-fmu scenarios/paper.toml -o out/Closed.fmu --signals-inside
  ftcosim run out/Loop.fmu --stop 2     # the container alone (inputs at their start)
"""


def cmd_export_fmu(args: argparse.Namespace) -> int:
    out = Path(args.output) if args.output else Path(args.scenario).with_suffix(".fmu")
    report = export_fmu(args.scenario, out, sets=parse_sets(args.set),
                        swap=parse_swaps(args.fmu), expose=args.expose or None,
                        inputs=args.input or None, signals_inside=args.signals_inside,
                        parallel=args.parallel)
    print(f"wrote {report.path}: FMI 3.0 container of {len(report.components)} components "
          f"({', '.join(report.components)}), {report.connections} connections; "
          f"{len(report.parameters)} parameters, {len(report.inputs)} inputs, "
          f"{len(report.outputs)} outputs")
    for note in report.notes:
        print(f"  note: {note}")
    return 0


def register(sub: Any) -> None:
    """Add ``export-fmu`` to the ``ftcosim`` subcommands (found via cli.PLUGIN_MODULES)."""
    p = sub.add_parser("export-fmu", help="write a scenario's loop as one FMI 3.0 CS FMU",
                       description="Write a scenario's components and wiring as one FMI 3.0 "
                                   "Co-Simulation FMU (FMPy's container FMU, native, no "
                                   "Python): the scenario's settings as its parameters, the "
                                   "signal-driven inputs as its inputs, chosen outputs.",
                       epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file or SSP archive")
    p.add_argument("-o", "--output", help="FMU to write (default: SCENARIO.fmu)")
    p.add_argument("--expose", action="append", metavar="COMP.VAR", default=[],
                   help="an output to expose (vector shorthand allowed); repeatable "
                        "(default: [record] variables, else every output)")
    p.add_argument("--input", action="append", metavar="COMP.VAR", default=[],
                   help="an unconnected input to expose; repeatable (signal-driven inputs "
                        "always are, unless --signals-inside)")
    p.add_argument("--signals-inside", action="store_true",
                   help="the signal sources as a native Signals FMU inside the container")
    p.add_argument("--parallel", action="store_true",
                   help="parallelDoStep: the container steps its components on threads")
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", default=[],
                   help="set a parameter before exporting; repeatable")
    p.add_argument("--fmu", action="append", metavar="COMP=FMU", default=[],
                   help="use this FMU file for component COMP; repeatable")
    p.set_defaults(func=cmd_export_fmu)
