"""Validation edges the mutation run once listed as "equivalent" (issue 26).

A grid that cannot be counted (the span overflows, or more steps than the grid's
integers: refused at check time with one line), an event on a scenario whose stop equals
its start (the schema's error, not an OverflowError), and the cache of sound FMU archives
(an unchanged FMU is read once per process, a rewritten one again).
"""
from __future__ import annotations

import os
import shutil
import struct
import zipfile
from pathlib import Path

import pytest

from ftcosim.cli import main
from ftcosim.master import check_scenario, fmufile
from ftcosim.master.errors import ScenarioError


def scenario(folder: Path, mocks: Path, experiment: str, extra: str = "") -> Path:
    path = folder / "s.toml"
    path.write_text(f'[experiment]\n{experiment}\n[components.gain]\nfmu = "{mocks}/Gain.fmu"\n'
                    + extra)
    return path


@pytest.mark.parametrize("experiment, says", [
    ("start = -1e308\nstop = 1e308\nstep = 1.0",
     "s.toml: [experiment] start = -1e+308, stop = 1e+308, step = 1.0: (stop - start) / step "
     "overflows: no grid of steps can span it"),
    ("stop = 1.0\nstep = 1e-300",
     "s.toml: [experiment] start = 0.0, stop = 1.0, step = 1e-300: 1e+300 steps, more than "
     "the 4.61e+18 a grid can count (a larger step or a shorter run)"),
])
def test_a_grid_that_cannot_be_counted_is_refused_at_check_time(
        tmp_path: Path, mocks: Path, capsys: pytest.CaptureFixture[str], experiment: str,
        says: str) -> None:
    path = scenario(tmp_path, mocks, experiment)
    with pytest.raises(ScenarioError) as err:
        check_scenario(path)
    assert err.value.problems == [says]
    for command in (["check", str(path)], ["run", str(path), "--out", str(tmp_path / "o")]):
        assert main(command) == 2
        assert capsys.readouterr().err.splitlines() == [f"ftcosim: error: {says}"]
    assert not (tmp_path / "o").exists()


def test_the_grid_counts_fewer_steps_than_the_index_of_never(tmp_path: Path,
                                                              mocks: Path) -> None:
    """2**62 (events.NEVER, "beyond every grid point") steps are refused, 2**61 pass; a
    span near the largest double passes with a step that keeps the count small."""
    with pytest.raises(ScenarioError, match=r"4.61e\+18 steps, more than the 4.61e\+18"):
        check_scenario(scenario(tmp_path, mocks, f"stop = {float(2**62)!r}\nstep = 1.0"))
    check_scenario(scenario(tmp_path, mocks, f"stop = {float(2**61)!r}\nstep = 1.0"))
    check_scenario(scenario(tmp_path, mocks, "start = -1e307\nstop = 1e307\nstep = 1e290"))


def test_an_event_on_a_scenario_whose_stop_is_its_start_gets_the_schema_error(
        tmp_path: Path, mocks: Path) -> None:
    """stop = start = 1e308 (the schema refuses it) and an event from -1e308: the partial
    scenario's events are checked too, but without a grid their windows are not computed
    (to_index of -1e308 on a grid from 1e308 would overflow)."""
    path = scenario(tmp_path, mocks, "start = 1e308\nstop = 1e308\nstep = 1.0",
                    '[[events]]\ntarget = "gain.u"\naction = "bias"\nvalue = 1.0\n'
                    'start = -1e308\n')
    with pytest.raises(ScenarioError) as err:
        check_scenario(path)
    assert err.value.problems == ["s.toml: [experiment] stop = 1e+308 must be > start = 1e+308"]


def _flip_a_byte_of_the_binary(fmu: Path, zip_file: type = zipfile.ZipFile) -> None:
    """One byte of the (stored, uncompressed) shared library flipped in place: same size
    (``zip_file``: the real class, bound before the test counts its uses)."""
    with zip_file(fmu) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".so"))
    data = bytearray(fmu.read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26:
                                                    info.header_offset + 30])
    data[info.header_offset + 30 + name_len + extra_len + info.compress_size // 2] ^= 0xFF
    with open(fmu, "r+b") as fh:
        fh.write(data)


def test_sound_archives_are_read_once_and_again_when_rewritten(
        tmp_path: Path, mocks: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fmu = tmp_path / "Gain.fmu"
    with zipfile.ZipFile(mocks / "Gain.fmu") as zin, \
            zipfile.ZipFile(fmu, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info))
    opened: list[Path] = []
    real = zipfile.ZipFile

    def counting(file, *args, **kwargs):
        opened.append(Path(file))
        return real(file, *args, **kwargs)

    monkeypatch.setattr(fmufile.zipfile, "ZipFile", counting)
    fmufile._check_archive(fmu)
    fmufile._check_archive(fmu)
    assert opened == [fmu]  # a campaign checks the same FMUs for every run: read once
    # A byte changed in place with size and modification time kept (a copy tool that
    # preserves times, a file system of coarse times): read again, and the damage found.
    st = fmu.stat()
    _flip_a_byte_of_the_binary(fmu)
    os.utime(fmu, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (fmu.stat().st_size, fmu.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)
    with pytest.raises(ValueError, match=r"Gain.fmu is a damaged zip archive: Bad CRC-32 "
                                         r"for file 'binaries/linux64/FtmGain.so'"):
        fmufile._check_archive(fmu)
    assert opened == [fmu, fmu]
    shutil.copy2(mocks / "Gain.fmu", fmu)  # a sound one again: read, then known
    fmufile._check_archive(fmu)
    fmufile._check_archive(fmu)
    assert opened == [fmu, fmu, fmu]


@pytest.mark.parametrize("step", ["0.0", "-0.1"])
def test_a_step_the_schema_refuses_is_its_only_problem(tmp_path: Path, mocks: Path,
                                                       step: str) -> None:
    """The partial scenario is checked on (events too) without dividing by the step."""
    path = scenario(tmp_path, mocks, f"stop = 1.0\nstep = {step}",
                    '[[events]]\ntarget = "gain.u"\naction = "bias"\nvalue = 1.0\nstart = 0.5\n')
    with pytest.raises(ScenarioError) as err:
        check_scenario(path)
    assert err.value.problems == [f"s.toml: [experiment] step = {float(step)!r} must be > 0"]
