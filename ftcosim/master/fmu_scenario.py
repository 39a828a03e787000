"""One FMU file as a scenario of one component: ``ftcosim run X.fmu``, as ``fmpy simulate``.

The experiment is the FMU's ``DefaultExperiment`` (fmpy's fallbacks where it gives none:
start 0, stop 1, the step (stop - start) / 500); start values come from ``sets``, inputs
from an optional CSV whose first column is time and whose other columns are named by input
variables (fmpy's input file); every output is recorded.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ftcosim.master.errors import ScenarioError

__all__ = ["component_name", "fmu_scenario", "load_fmu"]


def component_name(path: Path) -> str:
    """The one component's name: the file's stem in lower case (``Plant.fmu`` -> ``plant``),
    so that the result columns read ``plant.q[1]`` as in the scenarios."""
    name = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in path.stem.lower())
    return name or "fmu"


def _experiment(md: Any) -> dict[str, Any]:
    de = md.defaultExperiment
    start = float(de.startTime) if de is not None and de.startTime is not None else 0.0
    stop = float(de.stopTime) if de is not None and de.stopTime is not None else start + 1.0
    step = float(de.stepSize) if de is not None and de.stepSize is not None else None
    return {"start": start, "stop": stop, "step": step or (stop - start) / 500}


def _input_signals(md: Any, comp: str, inputs: Path, label: str) -> dict[str, Any]:
    from ftcosim.master.signals import read_table

    try:
        header, _data = read_table(inputs)
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{label}: --input {inputs}: {exc}") from None
    names = {v.name for v in md.modelVariables if v.causality == "input"}
    unknown = [h for h in header[1:] if h not in names]
    if unknown:
        raise ScenarioError(f"{label}: --input {inputs.name}: column "
                            f"{', '.join(repr(u) for u in unknown)} is no input of "
                            f"{md.modelName} (inputs: {', '.join(sorted(names)) or 'none'})")
    return {f"{comp}.{h}": {"type": "table", "file": str(inputs.resolve()), "column": h}
            for h in header[1:]}


def _settings(table: dict[str, Any], md: Any, comp: str, sets: dict[str, Any]) -> None:
    """``sets`` into the component's table: parameters as parameters, any other variable
    as a start value (``fmpy simulate --start-values`` sets both alike)."""
    from ftcosim.master.variables import resolve_names

    for key, value in sets.items():
        head, _, rest = key.partition(".")
        var = rest if head == comp else key
        found = resolve_names(md, var)
        kind = "start" if found and any(v.causality != "parameter" for v in found) \
            else "parameters"
        table.setdefault(kind, {})[var] = value


def fmu_scenario(path: str | Path, *, stop: float | None = None, step: float | None = None,
                 algorithm: str | None = None, sets: dict[str, Any] | None = None,
                 inputs: str | Path | None = None) -> Any:
    """The :class:`~ftcosim.master.specs.Scenario` that runs the FMU ``path`` alone.

    ``sets`` keys may name the component (``plant.q0[1]``) or the variable alone
    (``q0[1]``, ``fault[1].start``).
    """
    import ftcosim.master.scenario as S
    from ftcosim.master.fmufile import read_fmu

    path = Path(path).resolve()
    label = path.name
    try:
        md = read_fmu(path)
    except ValueError as exc:
        raise ScenarioError(f"{label}: {exc}") from None
    comp = component_name(path)
    doc: dict[str, Any] = {"description": f"{md.modelName} alone (ftcosim run {label})",
                           "experiment": _experiment(md),
                           "components": {comp: {"fmu": str(path)}}}
    if inputs is not None:
        doc["signals"] = _input_signals(md, comp, Path(inputs), label)
    _settings(doc["components"][comp], md, comp, sets or {})
    problems = S._apply_overrides(doc, label, stop, step, algorithm, None)
    c = S.SchemaChecker(label)
    c.problems.extend(problems)
    scenario = S.Scenario(path=path, experiment=S._experiment(c, doc),
                          components=S._components(c, doc), connections=[],
                          signals=S._signals(c, doc), events=[], record=S._record(c, doc),
                          resolved=doc)
    if c.problems:
        raise ScenarioError(c.problems, partial=scenario)
    return scenario


def load_fmu(path: str | Path, *, stop: float | None = None, step: float | None = None,
             algorithm: str | None = None, sets: dict[str, Any] | None = None) -> Any:
    """The ``.fmu`` loader of :func:`~ftcosim.master.scenario.load_scenario`."""
    return fmu_scenario(path, stop=stop, step=step, algorithm=algorithm, sets=sets)
