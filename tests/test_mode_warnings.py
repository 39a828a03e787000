"""Parameters that act only in some controller modes: the FMU's annotation, held against
the FMU itself; the check's warning; the barrier warning of mode pd.

The annotation (components/controller/controller_interface.py ``ACTS_IN``, written by the
build) says which parameters can change the command v in which mode. Every claim is run:
a parameter said not to act in a mode leaves v bit for bit as it was when changed, and
one said to act in a mode changes v there (but for the few that act only past a bound the
fixed inputs do not reach).
"""
from __future__ import annotations

import io
import math
import zipfile
from pathlib import Path

import pytest
from conftest import open_instance
from fixtures.scenarios import paper_loop

import ftcosim
from components.controller import controller_interface as itf
from components.controller import controller_model as cm
from ftcosim.master.modeparams import mode_table

#: Fixed inputs: e1 = (0.3, -0.35) inside the barrier (b1(0) = 1), tau_sd near u_M (so
#: that freeze_sat = 0.5 freezes), a fault torque phi for mode mb.
INPUTS = {"q[1]": 0.35, "q[2]": -0.25, "dq[1]": 0.4, "dq[2]": -0.3, "yd[1]": 0.05,
          "yd[2]": 0.1, "dyd[1]": 0.5, "dyd[2]": -0.2, "ddyd[1]": 1.0, "ddyd[2]": -0.5,
          "tau_sd[1]": 12.0, "tau_sd[2]": 9.5, "phi[1]": 0.7, "phi[2]": -0.4}
STEPS, H = 30, 1e-3
#: Act only once chi reaches its projection bounds or |e1| the barrier: not on INPUTS.
PAST_A_BOUND = {"chi_min[1]", "chi_min[2]", "chi_max[1]", "chi_max[2]", "barrier_floor"}
#: A valid other value per parameter where scaling by 1.25 would not do.
#: (zeta_r 0.5: tanh(r (v - zeta_r)) is -1 to the last bit for v near 0 and zeta_r = 10 or
#: 12.5; sgn_width 1: tanh(e2 / 0.01) and tanh(e2 / 0.0125) are both 1.)
OTHER = {"chi0[1]": -6.0, "chi0[2]": -6.0, "chi_min[1]": -7.4, "chi_min[2]": -7.4,
         "chi_max[1]": -5.1, "chi_max[2]": -5.1, "ft_p": 17, "ft_q": 13, "zeta_r[1]": 0.5,
         "zeta_r[2]": 0.5, "sgn_width": 1.0}


def _other(var) -> object:  # noqa: ANN001 - an fmpy ScalarVariable
    if var.name in OTHER:
        return OTHER[var.name]
    if var.type == "Boolean":
        return var.start not in ("true", "1")
    x = float(var.start)
    if var.min == "-1.0" and var.max == "1.0":
        return -x  # a sign
    return 0.5 if x == 0.0 else 1.25 * x


@pytest.fixture(scope="module")
def controller(native_fmus):
    inst = open_instance(native_fmus, "Controller")
    yield inst
    inst.fmu.freeInstance()


def _command(inst, mode: str, changed: dict[str, object]) -> list[float]:
    """v over STEPS steps of H on INPUTS, in ``mode`` with ``changed`` parameters."""
    inst.fmu.reset()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set({"mode": cm.MODES.index(mode) + 1, **changed, **INPUTS})
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    out = []
    for k in range(STEPS):
        inst.fmu.doStep(k * H, H)
        out += inst.get(itf.V)
    assert all(math.isfinite(v) for v in out), inst.log_text()
    return out


def test_the_annotation_is_the_interface_table(native_fmus, tmp_path, monkeypatch) -> None:
    from ftcosim.fmubuild import native

    # The FMI 3.0 description alone (what mode_table reads), without its Model Exchange
    # part (seconds to write); test_fmi3.py validates the whole FMU.
    monkeypatch.setattr(native, "add_model_exchange3", lambda root, itf: None)
    fmi3 = tmp_path / "fmi3.fmu"
    with zipfile.ZipFile(fmi3, "w") as z:
        z.writestr("modelDescription.xml", native.model_description3(itf, "{token}"))
    for path in (native_fmus.path("Controller"), fmi3):
        (switch, acts), = mode_table(path)
        assert switch == itf.MODE_SWITCH
        rows = {r["name"] for r in itf.VARIABLES if r["causality"] == "parameter"}
        want = {n: frozenset(itf.ACTS_IN[n.split("[")[0]]) for n in rows
                if n.split("[")[0] in itf.ACTS_IN}
        assert acts == want
        # b1 is an output in every mode; h_max is pd's sample grid under Model Exchange
        assert {"mode", "b_a", "b_l", "b_inf", "h_max"}.isdisjoint(acts)
        # the nominal model is set with the plant's whatever the mode (scenarios/paper.toml)
        assert {"m1", "g", "paper_eq50"}.isdisjoint(acts)


def test_every_claim_of_the_annotation_holds_on_the_fmu(controller, native_fmus) -> None:
    (_switch, acts), = mode_table(native_fmus.path("Controller"))
    variables = {v.name: v for v in controller.md.modelVariables}
    base = {mode: _command(controller, mode, {}) for mode in cm.MODES}
    assert len({tuple(v) for v in base.values()}) == len(cm.MODES)  # the modes differ
    idle, acting = [], set()
    for name, modes in acts.items():
        value = _other(variables[name])
        for mode in cm.MODES:
            changed = _command(controller, mode, {name: value}) != base[mode]
            if mode not in modes and changed:
                idle.append(f"{name} = {value!r} changes v in mode {mode}")
            if mode in modes and changed:
                acting.add(name)
    assert not idle
    assert set(acts) - acting == PAST_A_BOUND | {"l2"}  # l2: said to act in no mode
    # fmi2Reset restored every parameter: no run above saw the one before it
    assert {mode: _command(controller, mode, {}) for mode in cm.MODES} == base
    assert acts["l2"] == frozenset()


def _strip_annotation(src: Path, dest: Path) -> Path:
    """``src`` without its ftcosim annotation (an FMU of another tool)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                head, rest = text.split("<VendorAnnotations>", 1)
                data = (head.rstrip(" ") + rest.split("</VendorAnnotations>\n", 1)[1]).encode()
            zout.writestr(info, data)
    dest.write_bytes(buf.getvalue())
    return dest


def test_check_warns_about_a_parameter_the_mode_does_not_use(native_fmus, tmp_path) -> None:
    loop = paper_loop(tmp_path, native_fmus)
    wiring = ftcosim.check_scenario(loop, sets={"controller.Kp": [200.0, 30.0],
                                                "controller.rbf_width": 2.5})
    assert [w for w in wiring.warnings if "only in mode" in w] == [
        "loop.toml: component 'controller': controller.Kp[1], controller.Kp[2] act only "
        "in mode = pd; mode is ffdsc; set controller.mode = pd to use them"]
    pd = ftcosim.check_scenario(loop, sets={"controller.mode": "pd", "controller.Kp[1]": 9.0,
                                            "controller.K1[2]": 4.0, "controller.beta2": 1.0})
    assert [w for w in pd.warnings if "only in mode" in w] == [
        "loop.toml: component 'controller': controller.K1[2] acts only in mode = ffdsc, "
        "fdsc, uncompensated or mb; mode is pd",
        "loop.toml: component 'controller': controller.beta2 acts only in mode = ffdsc, "
        "uncompensated or mb; mode is pd"]
    mb = ftcosim.check_scenario(loop, sets={"controller.mode": "mb", "controller.m2": 0.9,
                                            "controller.l2": 0.3})
    assert [w for w in mb.warnings if "mode" in w] == [
        "loop.toml: component 'controller': controller.l2 acts in no mode: the FMU does not "
        "use it"]
    # Another tool's FMU says nothing of its modes: no warning, whatever is set.
    other = _strip_annotation(native_fmus.path("Controller"), tmp_path / "Controller.fmu")
    assert mode_table(other) == []
    plain = ftcosim.check_scenario(loop, sets={"controller.Kp[1]": 9.0},
                                   swap={"controller": other})
    assert not [w for w in plain.warnings if "only in mode" in w]


@pytest.mark.parametrize("base", ["paper.toml", *(f"paper_{m}.toml" for m in cm.MODES)])
def test_the_shipped_table2_scenarios_set_nothing_their_mode_ignores(native_fmus, tmp_path,
                                                                      base) -> None:
    wiring = ftcosim.check_scenario(paper_loop(tmp_path, native_fmus, base=base))
    assert not [w for w in wiring.warnings if " mode" in w]


@pytest.mark.parametrize("mode", ["pd", "ffdsc"])
def test_the_barrier_warning_says_what_the_mode_does(instantiate, mode) -> None:
    """Both flavours (controller.c and Controller.py say the same): in mode pd, which has
    no barrier term, nothing is said to be clamped."""
    inst = instantiate("Controller", {"mode": cm.MODES.index(mode) + 1, "b_a": 0.0,
                                      "b_inf": 1e-4}, initialize=False)
    inst.fmu.enterInitializationMode()
    inst.set(INPUTS)
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, H)
    (status, text), = [(s, m) for s, m in inst.messages if s == "WARNING"]
    assert "reached the output constraint b1 = 0.0001: constraint_margin <= 0" in text
    if mode == "pd":
        assert text.endswith("mode pd has no barrier term (its command -Kp e1 - Kd de1 "
                             "does not see b1)")
        assert "clamp" not in text
    else:
        assert text.endswith("the barrier term is clamped (barrier_floor = 0.001) so "
                             "values stay finite")


def _fmu_with(tmp_path: Path, annotation: str) -> Path:
    path = tmp_path / "x.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="2.0">'
                   f"<VendorAnnotations>{annotation}</VendorAnnotations><ModelVariables/>"
                   "</fmiModelDescription>")
    return path


def test_what_the_check_makes_of_an_annotation(tmp_path: Path) -> None:
    """A foreign tool's annotation, items the switch lacks and an empty ``modes``."""
    from types import SimpleNamespace as NS

    from ftcosim.master.modeparams import idle_in_mode

    items = [NS(name="a", value="1"), NS(name="b", value="2"), NS(name="c", value="3")]
    sw = NS(name="sw", type="Enumeration", start="1", declaredType=NS(items=items))
    x, y, z, w = (NS(name=n, type="Real") for n in "xyzw")
    md = NS(modelVariables=[sw, x, y, z, w])
    block = ('<ModeParameters switch="sw"><Parameter name="x" modes="b"/>'
             '<Parameter name="y" modes="b c"/><Parameter name="z" modes="nosuch"/>'
             '<Parameter name="w" modes=""/></ModeParameters>')
    ours = _fmu_with(tmp_path, f'<Tool name="ftcosim">{block}</Tool>')
    settings = [(x, 1.0), (y, 1.0), (z, 1.0), (w, 1.0)]
    assert idle_in_mode("s.toml", "k", ours, md, settings) == [
        "s.toml: component 'k': k.x acts only in sw = b; sw is a (the FMU's start value); "
        "set k.sw = b to use it",
        "s.toml: component 'k': k.y acts only in sw = b or c; sw is a (the FMU's start "
        "value)",
        "s.toml: component 'k': k.w acts in no sw: the FMU does not use it"]
    assert idle_in_mode("s.toml", "k", ours, md, [(sw, 2), *settings]) == [
        "s.toml: component 'k': k.w acts in no sw: the FMU does not use it"]
    (tmp_path / "o").mkdir()
    other = _fmu_with(tmp_path / "o", f'<Tool name="othertool">{block}</Tool>')
    assert idle_in_mode("s.toml", "k", other, md, settings) == []
