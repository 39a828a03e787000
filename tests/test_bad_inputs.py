"""Inputs that used to end in a traceback or an unclear message (issue 11, point 5): each
gives exit 2 (or a warning), one line per problem naming the file, and no traceback."""
from __future__ import annotations

import shutil
import struct
import textwrap
import zipfile
from pathlib import Path

import pytest

from ftcosim.cli import main, one_line

BASE = """
[experiment]
stop = 0.5
step = 0.1

[components.src]
fmu = "{m}/Source.fmu"
[components.int]
fmu = "{m}/Integrator.fmu"

[connections]
"src.y" = "int.u"
"""


def write(path: Path, mocks: Path, text: str = "") -> Path:
    path.write_text((BASE + textwrap.dedent(text)).replace("{m}", str(mocks)),
                    encoding="utf-8")
    return path


def outcome(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """Exit code and stderr lines; no traceback, every line with the ftcosim prefix."""
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert all(line.startswith(("ftcosim: error: ", "ftcosim: warning: ")) for line in lines), \
        lines
    return code, lines


def rewrite_member(src: Path, dest: Path, member: str, edit, *,
                   method: int = zipfile.ZIP_DEFLATED) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", method) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            zout.writestr(info.filename, edit(data) if info.filename == member else data)
    return dest


# ---- a damaged FMU archive ---------------------------------------------------------------

@pytest.fixture
def bad_crc(mocks: Path, tmp_path: Path) -> Path:
    """A copy of Gain.fmu, stored uncompressed, with one byte of its binary flipped."""
    stored = rewrite_member(mocks / "Gain.fmu", tmp_path / "Stored.fmu", "", bytes,
                            method=zipfile.ZIP_STORED)
    with zipfile.ZipFile(stored) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".so"))
    data = bytearray(stored.read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26:
                                                    info.header_offset + 30])
    data[info.header_offset + 30 + name_len + extra_len + info.compress_size // 2] ^= 0xFF
    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(bytes(data))
    return bad


def test_fmu_with_a_bad_crc(tmp_path, mocks, bad_crc, capsys) -> None:
    path = write(tmp_path / "s.toml", mocks, f'[components.g]\nfmu = "{bad_crc}"\n')
    want = ("component 'g': Bad.fmu is a damaged zip archive: Bad CRC-32 for file "
            "'binaries/linux64/FtmGain.so'")
    for command in (["check", str(path)], ["run", str(path), "--out", str(tmp_path / "o")]):
        code, lines = outcome(command, capsys)
        assert (code, lines) == (2, [f"ftcosim: error: s.toml: {want}"])
    assert not (tmp_path / "o").exists()  # refused before anything was loaded
    code, lines = outcome(["info", str(bad_crc)], capsys)
    assert (code, lines) == (2, ["ftcosim: error: Bad.fmu: Bad.fmu is a damaged zip archive: "
                                 "Bad CRC-32 for file 'binaries/linux64/FtmGain.so'"])


def test_a_damaged_member_is_named_when_the_zip_error_does_not(tmp_path, mocks,
                                                               capsys) -> None:
    """Corrupt deflated data: zlib's message names no file, so the member is added."""
    with zipfile.ZipFile(mocks / "Gain.fmu") as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".so"))
        assert info.compress_type == zipfile.ZIP_DEFLATED
    data = bytearray((mocks / "Gain.fmu").read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26:
                                                    info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len
    data[start:start + 64] = bytes(range(64))  # not a deflate stream any more
    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(bytes(data))
    code, lines = outcome(["info", str(bad)], capsys)
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith("ftcosim: error: Bad.fmu: Bad.fmu is a damaged zip archive "
                               "(member 'binaries/linux64/FtmGain.so'): ")


@pytest.mark.parametrize(("xml", "reason"), [
    (b'<?xml version="1.0"?>\n<fmu fmiVersion="2.0"/>',
     "root element <fmu>, expected <fmiModelDescription>"),
    (b'<?xml version="1.0"?>\n<fmiModelDescription modelName="m"/>', "no fmiVersion"),
    (b'<?xml version="1.0"?>\n', "not well-formed XML: no element found: line 2, column 0"),
])
def test_a_model_description_that_is_not_one(tmp_path, mocks, capsys, xml, reason) -> None:
    fmu = rewrite_member(mocks / "Gain.fmu", tmp_path / "Odd.fmu", "modelDescription.xml",
                         lambda _data: xml)
    assert outcome(["info", str(fmu)], capsys) == (2, [
        f"ftcosim: error: Odd.fmu: unreadable modelDescription.xml in Odd.fmu: {reason}"])


@pytest.fixture(scope="module")
def reference_fmi3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ftcosim.fmubuild.native import build_native

    return build_native("Reference", tmp_path_factory.mktemp("ref3"), fmi=3,
                        platforms=["linux64"])


def test_a_model_structure_naming_an_unknown_value_reference(tmp_path, reference_fmi3,
                                                             capsys) -> None:
    """fmpy raises a bare KeyError for it (FMI 3.0): still one line naming the FMU."""
    import re

    fmu = rewrite_member(reference_fmi3, tmp_path / "Odd3.fmu", "modelDescription.xml",
                         lambda d: re.sub(rb'<Output valueReference="\d+"',
                                          b'<Output valueReference="9999"', d, count=1))
    assert outcome(["info", str(fmu)], capsys) == (2, [
        "ftcosim: error: Odd3.fmu: unreadable modelDescription.xml in Odd3.fmu: refers to "
        "9999, which it does not define"])


def test_an_fmi3_array_variable_is_refused_by_name(tmp_path, reference_fmi3, capsys) -> None:
    import re

    def array(data: bytes) -> bytes:
        m = re.search(rb'<Float64 name="yd\[1\]"[^>]*?(/>)', data)
        return data[:m.start(1)] + b'><Dimension start="2"/></Float64>' + data[m.end(1):]

    fmu = rewrite_member(reference_fmi3, tmp_path / "Arr.fmu", "modelDescription.xml", array)
    path = tmp_path / "s.toml"
    path.write_text(f'[components.r]\nfmu = "{fmu}"\n')
    assert outcome(["check", str(path)], capsys) == (2, [
        "ftcosim: error: s.toml: component 'r': variable 'yd[1]' is an array (Float64); the "
        "master supports scalar FMI 3.0 variables only"])


def test_fmi_version_edited_to_1_0(tmp_path, mocks, capsys) -> None:
    old = rewrite_member(mocks / "Gain.fmu", tmp_path / "Old.fmu", "modelDescription.xml",
                         lambda d: d.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"'))
    path = write(tmp_path / "s.toml", mocks, f'[components.g]\nfmu = "{old}"\n')
    assert outcome(["check", str(path)], capsys) == (2, [
        "ftcosim: error: s.toml: component 'g': Old.fmu is FMI 1.0; FMI 2.0 and 3.0 are "
        "supported"])
    assert outcome(["info", str(old)], capsys) == (2, [
        "ftcosim: error: Old.fmu: Old.fmu is FMI 1.0; FMI 2.0 and 3.0 are supported"])


def test_duplicate_variable_names_in_an_fmu(tmp_path, mocks, capsys) -> None:
    def twice(data: bytes) -> bytes:
        text = data.decode()
        start = text.index('<ScalarVariable name="k"')
        block = text[start:text.index("</ScalarVariable>", start) + len("</ScalarVariable>")]
        copy = block.replace('valueReference="', 'valueReference="9')
        return text.replace(block, block + copy).encode()

    dup = rewrite_member(mocks / "Gain.fmu", tmp_path / "Dup.fmu", "modelDescription.xml",
                         twice)
    path = write(tmp_path / "s.toml", mocks, f'[components.g]\nfmu = "{dup}"\n')
    assert outcome(["check", str(path)], capsys) == (2, [
        "ftcosim: error: s.toml: component 'g': Dup.fmu declares the variable name 'k' "
        "more than once"])
    assert outcome(["info", str(dup)], capsys)[0] == 2


# ---- scenario files ------------------------------------------------------------------------

def test_extends_chain_of_a_thousand_files(tmp_path, mocks, capsys) -> None:
    write(tmp_path / "s1000.toml", mocks, '[components.src.parameters]\nslope = 2.0\n')
    for i in range(1000):
        (tmp_path / f"s{i}.toml").write_text(f'extends = "s{i + 1}.toml"\n', encoding="utf-8")
    assert main(["check", str(tmp_path / "s0.toml")]) == 0
    assert "s0.toml: OK: 2 components" in capsys.readouterr().out
    # The same chain closed into a cycle at its far end.
    (tmp_path / "s1000.toml").write_text('extends = "s0.toml"\n', encoding="utf-8")
    code, lines = outcome(["check", str(tmp_path / "s0.toml")], capsys)
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith("ftcosim: error: s0.toml: extends cycle: s0.toml -> s1.toml")
    assert lines[0].endswith("s999.toml -> s1000.toml -> s0.toml")


def test_extends_chain_result_is_the_merge(tmp_path, mocks) -> None:
    from ftcosim.master.scenario import load_scenario

    write(tmp_path / "s50.toml", mocks, '[components.src.parameters]\nslope = 2.0\n')
    for i in range(50):
        (tmp_path / f"s{i}.toml").write_text(
            f'extends = "s{i + 1}.toml"\n[components.src.parameters]\n'
            f'offset = {float(i)}\n' + ("slope = 3.0\n" if i == 7 else ""), encoding="utf-8")
    # The nearest file wins: offset from s0, slope from s7 (over s50's).
    assert load_scenario(tmp_path / "s0.toml").components["src"].parameters == {
        "slope": 3.0, "offset": 0.0}


def test_non_utf8_scenario_names_the_file(tmp_path, mocks, capsys) -> None:
    path = write(tmp_path / "s.toml", mocks)
    path.write_bytes(path.read_bytes().replace(b"stop = 0.5", b"stop = 0.5 # \xff"))
    code, lines = outcome(["check", str(path)], capsys)
    offset = path.read_bytes().index(b"\xff")
    assert (code, lines) == (2, [f"ftcosim: error: s.toml: not UTF-8 text (byte 0xff at "
                                 f"offset {offset}); scenario files are UTF-8"])
    child = tmp_path / "child.toml"
    child.write_text('extends = "s.toml"\n', encoding="utf-8")
    code, lines = outcome(["run", str(child), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and lines[0].startswith("ftcosim: error: s.toml: not UTF-8 text")


def test_error_text_with_a_newline_stays_on_one_line(tmp_path, mocks, capsys) -> None:
    path = write(tmp_path / "s.toml", mocks, '[record]\n"every\\nother" = 2\n')
    code, lines = outcome(["check", str(path)], capsys)
    assert code == 2
    assert lines == ["ftcosim: error: s.toml: unknown key 'every other' in [record]; "
                     "did you mean 'every'? allowed: every, format, interval, variables"]
    assert one_line("a\n  b\r\n\nc ") == "a b c"


# ---- events that can never act ---------------------------------------------------------------

@pytest.mark.parametrize(("window", "warning"), [
    ("start = -2.0\nstop = -1.0", "event #1 on 'int.u' can never act: its window ends at "
     "t = -1 s, at or before start = 0 s"),
    ("start = -2.0\nstop = 0.0", "event #1 on 'int.u' can never act: its window ends at "
     "t = 0 s, at or before start = 0 s"),  # the window ends exactly at t0
    ("start = 0.5", "event #1 on 'int.u' can never act: its window starts at t = 0.5 s, at "
     "or after the end of the run at t = 0.5 s"),
    ("start = 7.0\nstop = 9.0", "event #1 on 'int.u' can never act: its window starts at "
     "t = 7 s, at or after the end of the run at t = 0.5 s"),
    ("start = 0.4\nstop = 0.41", None),
    ("stop = 0.1", None),
])
def test_idle_input_event_is_warned(tmp_path, mocks, capsys, window, warning) -> None:
    path = write(tmp_path / "s.toml", mocks, f"""
        [[events]]
        target = "int.u"
        action = "override"
        value = 1.0
        {window}
        """.replace("\n        ", "\n"))
    code, lines = outcome(["check", str(path)], capsys)
    idle = [line for line in lines if "can never act" in line]
    assert code == 0
    assert idle == ([f"ftcosim: warning: s.toml: {warning}"] if warning else [])


def test_output_event_at_the_last_point_acts_and_is_not_warned(tmp_path, mocks,
                                                               capsys) -> None:
    path = write(tmp_path / "s.toml", mocks, """
        [[events]]
        target = "src.y"
        action = "override"
        value = 42.0
        start = 0.5
        """.replace("\n        ", "\n"))
    code, lines = outcome(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and not [line for line in lines if "can never act" in line]
    from ftcosim.master.results import read_csv

    data = read_csv(tmp_path / "o" / "s.csv")
    assert data["src.y"][-1] == 42.0 and data["src.y"][-2] != 42.0


# ---- ftcosim plot ---------------------------------------------------------------------------

GOOD_CSV = '"time","src.y"\n0.0,1.0\n0.1,2.0\n'


@pytest.mark.parametrize(("content", "message"), [
    (b"", "r.csv: not a result CSV of ftcosim run: the file is empty"),
    (b'"time","src.y"\n', "r.csv: no rows to plot (a header only)"),
    (b"\x89PNG\r\n\x1a\n\x00\xff", "r.csv: not a result CSV of ftcosim run (not UTF-8 text: "
     "byte 0x89 at offset 0)"),
    (b'"time","src.y"\n0.0,abc\n', "r.csv: not a result CSV of ftcosim run: could not "
     "convert string 'abc' to float64 at row 0, column 2."),
    (b'"time","src.y"\n0.0,1.0\n0.1\n', "r.csv: not a result CSV of ftcosim run: the number "
     "of columns changed from 2 to 1 at row 2; use `usecols` to select a subset and avoid "
     "this error"),
    (b'"time","src.y","x"\n0.0,1.0\n', "r.csv: not a result CSV of ftcosim run: 3 names in "
     "the header, 2 values in a row"),
])
def test_plot_of_a_bad_csv(tmp_path, capsys, content, message) -> None:
    (tmp_path / "r.csv").write_bytes(content)
    code, lines = outcome(["plot", str(tmp_path / "r.csv"), "--png", str(tmp_path / "r.png")],
                          capsys)
    assert (code, lines) == (2, [f"ftcosim: error: {message}"])
    assert not (tmp_path / "r.png").exists()


@pytest.mark.parametrize("meta", [None, b"", b"[1, 2", b'{"fmus": [1]}', b'[{"fmus": 1}]',
                                  b'{"fmus": {"src": {"path": 5}}}', b"\xff\xfe{}",
                                  b'{"fmus": {"src": {"path": "/nonexistent/S.fmu"}}}'])
def test_plot_beside_a_missing_or_garbage_json(tmp_path, capsys, meta) -> None:
    (tmp_path / "r.csv").write_text(GOOD_CSV, encoding="utf-8")
    if meta is not None:
        (tmp_path / "r.json").write_bytes(meta)
    code, lines = outcome(["plot", str(tmp_path / "r.csv"), "--png", str(tmp_path / "r.png")],
                          capsys)
    assert code == 0 and (tmp_path / "r.png").stat().st_size > 0
    if meta is None or b"nonexistent" not in meta:
        assert lines == ["ftcosim: warning: r.csv: no units: r.json (written beside the CSV "
                         "by ftcosim run) is missing or unreadable"]
    else:  # a readable JSON naming an FMU that is gone: plotted without that unit
        assert lines == []


def test_plot_copes_with_a_copy_of_a_real_result(tmp_path, mocks, capsys) -> None:
    path = write(tmp_path / "s.toml", mocks)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 0
    shutil.copy(tmp_path / "o" / "s.csv", tmp_path / "copy.csv")
    code, lines = outcome(["plot", str(tmp_path / "copy.csv"), "int.x"], capsys)
    assert code == 0 and lines[0].startswith("ftcosim: warning: copy.csv: no units: copy.json")
    code, lines = outcome(["plot", str(tmp_path / "o" / "s.csv"), "int.x"], capsys)
    assert (code, lines) == (0, [])


def test_an_input_event_in_a_run_of_no_steps_is_warned(tmp_path, mocks, capsys) -> None:
    """stop - start below one step: the grid is t0 alone, where no input event can act."""
    path = write(tmp_path / "s.toml", mocks, """
        [[events]]
        target = "int.u"
        action = "bias"
        value = 1.0
        start = 0.0
        """).read_text().replace("stop = 0.5", "stop = 0.05")
    (tmp_path / "s.toml").write_text(path)
    code, lines = outcome(["check", str(tmp_path / "s.toml")], capsys)
    assert code == 0
    assert [line for line in lines if "can never act" in line] == [
        "ftcosim: warning: s.toml: event #1 on 'int.u' can never act: its window starts at "
        "t = 0 s, at or after the end of the run at t = 0 s"]
