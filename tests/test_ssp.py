"""SSP 1.0 export and import: archive content, schema validity, round trip, CLI, errors."""
from __future__ import annotations

import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import FmuBuilds, available

from ftcosim.master.errors import ScenarioError
from ftcosim.master.runner import run
from ftcosim.master.scenario import load_scenario
from ftcosim.ssp import NS, export_ssp, load_ssp

pytestmark = pytest.mark.skipif(not available("Actuator"), reason="Actuator wrapper missing")


@pytest.fixture(scope="module")
def loop_toml(fmus: FmuBuilds, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Actuator -> plant, both driven by sine sources, one timed event, a fault kind set."""
    path = tmp_path_factory.mktemp("ssp") / "loop.toml"
    path.write_text(textwrap.dedent(f"""
        description = "actuator drives plant"
        [experiment]
        stop = 0.5
        step = 0.001
        algorithm = "jacobi"
        [components.actuator]
        fmu = "{fmus.path('Actuator')}"
        parameters = {{ "fault[1].kind" = "stuck", "fault[1].start" = 0.2 }}
        [components.plant]
        fmu = "{fmus.path('Plant')}"
        parameters = {{ paper_eq50 = true, "q0" = [0.1, 0.9] }}
        [connections]
        "actuator.tau" = "plant.tau"
        [signals]
        "actuator.v" = {{ type = "sine", amplitude = 5.0, omega = 3.0 }}
        "plant.tau_ext" = {{ type = "step", time = 0.25, after = [1.0, -0.5] }}
        [[events]]
        target = "plant.tau[1]"
        action = "bias"
        value = 0.1
        start = 0.3
        stop = 0.4
        [record]
        variables = ["plant.q", "actuator.tau"]
    """), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def exported(loop_toml: Path) -> tuple[Path, object]:
    out = loop_toml.with_suffix(".ssp")
    return out, export_ssp(loop_toml, out)


def ssd(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


def test_archive_content_and_report(exported: tuple[Path, object]) -> None:
    path, report = exported
    with zipfile.ZipFile(path) as zf:
        names = sorted(zf.namelist())
    assert names == ["SystemStructure.ssd", "resources/Actuator.fmu", "resources/Plant.fmu",
                     "resources/Signals.fmu", "resources/actuator.ssv", "resources/plant.ssv"]
    assert report.components == ["actuator", "plant", "signals"]
    assert report.connections == 2 + 4  # actuator.tau -> plant.tau, four signal outputs
    assert report.left_out == ["event #1 on 'plant.tau[1]' (bias 0.1 from 0.3 s to 0.4 s)"]
    assert any("fault[1].kind" in n and "libcosim ignores" in n for n in report.notes)


def test_ssd_structure(exported: tuple[Path, object]) -> None:
    root = ssd(exported[0])
    assert root.get("version") == "1.0"
    comps = {c.get("name"): c for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    assert comps["plant"].get("source") == "resources/Plant.fmu"
    conn = {c.get("name"): c for c in comps["plant"].findall("ssd:Connectors/ssd:Connector", NS)}
    assert conn["tau_ext[1]"].get("kind") == "input"
    assert conn["q[1]"].find("ssc:Real", NS).get("unit") == "rad"
    units = {u.get("name"): u.find("ssc:BaseUnit", NS).attrib
             for u in root.findall("ssd:Units/ssc:Unit", NS)}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"}
    pairs = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.findall("ssd:System/ssd:Connections/"
                                                           "ssd:Connection", NS)}
    assert ("actuator", "tau[2]", "plant", "tau[2]") in pairs
    assert ("signals", "plant.tau_ext[1]", "plant", "tau_ext[1]") in pairs
    de = root.find("ssd:DefaultExperiment", NS)
    assert (float(de.get("startTime")), float(de.get("stopTime"))) == (0.0, 0.5)
    fixed = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(fixed.get("baseStepSize")) == 0.001


def test_ssv_values(exported: tuple[Path, object]) -> None:
    with zipfile.ZipFile(exported[0]) as zf:
        root = ET.fromstring(zf.read("resources/plant.ssv"))
    values = {p.get("name"): (p[0].tag.rpartition("}")[2], p[0].get("value"))
              for p in root.findall("ssv:Parameters/ssv:Parameter", NS)}
    assert values == {"paper_eq50": ("Boolean", "true"), "q0[1]": ("Real", "0.1"),
                      "q0[2]": ("Real", "0.9")}


def test_fmpy_schema_validation_accepts_archive(exported: tuple[Path, object]) -> None:
    from fmpy.ssp.ssd import read_ssd

    sys_ = read_ssd(str(exported[0]), validate=True).system
    assert [e.name for e in sys_.elements] == ["actuator", "plant", "signals"]
    assert len(sys_.connections) == 6


def test_load_ssp_round_trip(exported: tuple[Path, object], loop_toml: Path) -> None:
    sc = load_ssp(exported[0])
    toml = load_scenario(loop_toml)
    assert list(sc.components) == ["actuator", "plant", "signals"]
    assert sc.components["plant"].parameters == {"paper_eq50": True, "q0[1]": 0.1,
                                                 "q0[2]": 0.9}
    assert sc.components["actuator"].parameters["fault[1].kind"] == 3  # Integer value
    assert (sc.experiment.start, sc.experiment.stop, sc.experiment.step,
            sc.experiment.algorithm) == (toml.experiment.start, toml.experiment.stop,
                                         toml.experiment.step, toml.experiment.algorithm)
    assert sc.experiment.order == ["actuator", "plant", "signals"]  # signals stepped last
    assert sc.record.variables == toml.record.variables
    assert sc.signals == [] and sc.events == []
    assert load_scenario(exported[0]).components.keys() == sc.components.keys()


def test_run_ssp_matches_toml_without_events(exported: tuple[Path, object], loop_toml: Path,
                                             tmp_path: Path) -> None:
    """The generated Signals FMU feeds the same values at the same steps as the master's
    own sources, so the SSP run equals the TOML run once the (left out) event is removed."""
    text = loop_toml.read_text(encoding="utf-8")
    no_event = tmp_path / "no_event.toml"
    no_event.write_text(text[:text.index("[[events]]")] + text[text.index("[record]"):],
                        encoding="utf-8")
    ssp = run(exported[0]).data
    toml = run(no_event).data
    for name in ("plant.q[1]", "plant.q[2]", "actuator.tau[1]", "actuator.tau[2]"):
        np.testing.assert_array_equal(ssp[name], toml[name], err_msg=name)
    with_event = run(loop_toml).data
    assert np.max(np.abs(with_event["plant.q[1]"] - ssp["plant.q[1]"])) > 1e-6


def test_overrides_apply_to_ssp(exported: tuple[Path, object]) -> None:
    sc = load_ssp(exported[0], stop=0.1, algorithm="gs", sets={"plant.g": 9.0})
    assert (sc.experiment.stop, sc.experiment.algorithm) == (0.1, "gauss-seidel")
    assert sc.components["plant"].parameters["g"] == 9.0
    result = run(exported[0], stop=0.05)
    assert result.meta["steps"] == 50


def test_cli_export_and_run(loop_toml: Path, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    from ftcosim.cli import main

    out = tmp_path / "cli.ssp"
    assert main(["export-ssp", str(loop_toml), "-o", str(out), "--set",
                 "plant.paper_eq50=false"]) == 0
    text = capsys.readouterr().out
    assert "3 components" in text and "left out (no SSP form): event #1" in text
    assert load_ssp(out).components["plant"].parameters["paper_eq50"] is False
    # --out into tmp_path: the default (out/<name>) is relative to the checkout.
    assert main(["run", str(out), "--stop", "0.02", "--out", str(tmp_path / "run")]) == 0
    assert "completed 20 steps" in capsys.readouterr().out
    assert sorted(p.suffix for p in (tmp_path / "run").iterdir()) == [".csv", ".json"]


def test_bad_archives_are_scenario_errors(tmp_path: Path, exported: tuple[Path, object]) -> None:
    not_zip = tmp_path / "x.ssp"
    not_zip.write_text("hello", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not an SSP archive"):
        load_ssp(not_zip)
    with pytest.raises(ScenarioError, match="not found"):
        load_ssp(tmp_path / "missing.ssp")
    # A schema violation (a Connection without endConnector) is reported by the validator.
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(exported[0]) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.namelist():
            data = zin.read(item)
            if item == "SystemStructure.ssd":
                data = data.replace(b'endConnector="tau[1]"', b"", 1)
            zout.writestr(item, data)
    with pytest.raises(ScenarioError, match="Failed to validate"):
        load_ssp(bad)


def test_gauss_seidel_run_of_ssp_matches_toml(loop_toml: Path, tmp_path: Path) -> None:
    """The exporter orders the Signals FMU last, so Gauss-Seidel hands the plant f(t_k)
    for the step from t_k, as the master's own sources do.

    Exact only when no signal drives a direct-feedthrough input: for those the master
    re-reads the consumer's outputs with the signal at t_k+1 after its step, which a
    source FMU stepped last cannot reproduce (docs/interop.md).
    """
    text = loop_toml.read_text(encoding="utf-8")
    text = text[:text.index("[[events]]")] + text[text.index("[record]"):]
    gs = tmp_path / "gs.toml"
    lines = [line for line in text.splitlines() if not line.startswith('"actuator.v"')]
    gs.write_text("\n".join(lines).replace('"jacobi"', '"gauss-seidel"') + "\n",
                  encoding="utf-8")
    assert "actuator.v" not in load_scenario(gs).resolved["signals"]
    ssp = tmp_path / "gs.ssp"
    export_ssp(gs, ssp)
    assert load_ssp(ssp).experiment.order[-1] == "signals"
    a, b = run(ssp).data, run(gs).data
    for name in ("plant.q[1]", "plant.q[2]", "actuator.tau[1]", "actuator.tau[2]"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_signals_fmu_reproduces_every_source_kind(fmus: FmuBuilds, tmp_path: Path) -> None:
    """constant, ramp, table and a step switching exactly on a grid point, each driving one
    plant input: the SSP run (Signals FMU) equals the TOML run (master's sources).

    With h = 0.01 the running sum 0.06 + 0.01 is 0.06999999999999999 < 0.07 = 7 h: without
    the Signals FMU's snap to t0 + k h the step at t = 0.07 would switch one step late."""
    (tmp_path / "table.csv").write_text("time,u\n0,0\n0.03,1\n0.06,-1\n", encoding="utf-8")
    toml = tmp_path / "kinds.toml"
    toml.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.1
        step = 0.01
        algorithm = "jacobi"
        [components.plant]
        fmu = "{fmus.path('Plant')}"
        [signals]
        "plant.tau[1]" = {{ type = "constant", value = 0.7 }}
        "plant.tau[2]" = {{ type = "ramp", slope = -20.0, start = 0.02, stop = 0.05 }}
        "plant.tau_ext[1]" = {{ type = "table", file = "table.csv" }}
        "plant.tau_ext[2]" = {{ type = "step", time = 0.07, before = 1.0, after = -3.0 }}
    """), encoding="utf-8")
    ssp = tmp_path / "kinds.ssp"
    export_ssp(toml, ssp)
    a, b = run(ssp).data, run(toml).data
    for name in ("q[1]", "q[2]", "dq[1]", "dq[2]"):
        np.testing.assert_array_equal(a[f"plant.{name}"], b[f"plant.{name}"], err_msg=name)


def test_foreign_ssp_with_inline_parameters(fmus: FmuBuilds, tmp_path: Path) -> None:
    """An SSP written by another tool: inline ParameterValues, no org.ftcosim annotation."""
    ssd_text = textwrap.dedent("""\
        <?xml version="1.0" encoding="UTF-8"?>
        <ssd:SystemStructureDescription version="1.0" name="free"
            xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
            xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
            xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
            xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
          <ssd:System name="free">
            <ssd:Elements>
              <ssd:Component name="arm" source="resources/Plant.fmu">
                <ssd:ParameterBindings>
                  <ssd:ParameterBinding>
                    <ssd:ParameterValues>
                      <ssv:ParameterSet version="1.0" name="p">
                        <ssv:Parameters>
                          <ssv:Parameter name="paper_eq50">
                            <ssv:Boolean value="true"/></ssv:Parameter>
                          <ssv:Parameter name="q0[2]"><ssv:Real value="0.25"/></ssv:Parameter>
                          <ssv:Parameter name="tau_ext[1]"><ssv:Real value="0.5"/></ssv:Parameter>
                        </ssv:Parameters>
                      </ssv:ParameterSet>
                    </ssd:ParameterValues>
                  </ssd:ParameterBinding>
                </ssd:ParameterBindings>
              </ssd:Component>
            </ssd:Elements>
          </ssd:System>
          <ssd:DefaultExperiment startTime="0" stopTime="0.2">
            <ssd:Annotations>
              <ssc:Annotation type="com.opensimulationplatform">
                <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.01"/></osp:Algorithm>
              </ssc:Annotation>
            </ssd:Annotations>
          </ssd:DefaultExperiment>
        </ssd:SystemStructureDescription>
        """)
    ssp = tmp_path / "free.ssp"
    with zipfile.ZipFile(ssp, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd_text)
        zf.write(fmus.path("Plant"), "resources/Plant.fmu")
    sc = load_ssp(ssp)
    assert (sc.experiment.stop, sc.experiment.step, sc.experiment.algorithm) == \
        (0.2, 0.01, "jacobi")
    assert sc.components["arm"].parameters == {"paper_eq50": True, "q0[2]": 0.25}
    assert sc.components["arm"].start == {"tau_ext[1]": 0.5}  # an input: a start value
    assert sc.record.variables is None
    d = run(ssp).data
    assert d["arm.q[2]"][0] == 0.25 and len(d) == 21


PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


@pytest.mark.skipif(not (PAPER.is_file() and all(
    available(n) for n in ("Reference", "Controller", "Plant"))),
    reason="the paper loop needs scenarios/paper.toml and every component wrapper")
def test_paper_loop_ssp_equals_toml_gauss_seidel(fmus: FmuBuilds, tmp_path: Path) -> None:
    """The paper scenario (Gauss-Seidel, disturbance as a sine source on a state-only input)
    exported and run from the SSP gives every recorded value of the TOML run, bit for bit."""
    lines = [f'extends = "{PAPER}"', "[experiment]", "stop = 0.5", "[record]", "every = 5"]
    for name in ("Reference", "Controller", "Actuator", "Plant"):
        lines += [f"[components.{name.lower()}]", f'fmu = "{fmus.path(name)}"']
    toml = tmp_path / "paper_short.toml"
    toml.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ssp = tmp_path / "paper_short.ssp"
    export_ssp(toml, ssp)
    a, b = run(ssp), run(toml)
    assert a.meta["algorithm"] == b.meta["algorithm"] == "gauss-seidel"
    names = b.data.dtype.names
    assert set(names) <= set(a.data.dtype.names)  # plus the Signals FMU's outputs
    for name in names:
        np.testing.assert_array_equal(a.data[name], b.data[name], err_msg=name)
