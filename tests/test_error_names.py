"""Issue 25, item 7: an error about a file names the file (campaign table, campaign-report).

No FMU is run: the failures happen before the first run or after the last.
"""
from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ftcosim.campaign.table import Table

ROOT = Path(__file__).resolve().parents[1]
FULL = Path("/dev/full")  # every write fails with ENOSPC


@pytest.mark.skipif(not FULL.exists(), reason="/dev/full (Linux) is needed to fill a disk")
def test_a_results_table_that_cannot_be_written_is_named(tmp_path: Path) -> None:
    results = tmp_path / "results.csv"
    results.symlink_to(FULL)
    table = Table(results, ["id", "status"])
    with pytest.raises(OSError) as info:
        table.open()  # the header line is the first write
    assert info.value.errno == errno.ENOSPC
    assert str(results) in str(info.value), str(info.value)
    with pytest.raises(OSError, match="results.csv"):  # the buffered line fails again
        table.close()
    assert table.fh is None


@pytest.mark.skipif(not FULL.exists(), reason="/dev/full (Linux) is needed to fill a disk")
def test_a_campaign_on_a_full_disk_says_which_file(tmp_path: Path) -> None:
    """Through the command line: one line naming results.csv, exit 2, no traceback."""
    (tmp_path / "base.toml").write_text(
        f'extends = "{ROOT / "scenarios" / "paper.toml"}"\n[experiment]\nstop = 0.01\n',
        encoding="utf-8")
    (tmp_path / "c.toml").write_text(
        'scenario = "base.toml"\n[[axes]]\nname = "g"\ntarget = "plant.g"\n'
        "values = [9.0, 9.8]\n", encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").symlink_to(FULL)
    if not all((ROOT / "fmus" / f"{n}.fmu").is_file() for n in ("Plant", "Controller")):
        pytest.skip("the FMUs of fmus/ are not built")
    proc = subprocess.run([sys.executable, "-m", "ftcosim", "campaign", str(tmp_path / "c.toml"),
                           "--out", str(out), "--workers", "1"], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.returncode != 0
    assert "No space left on device" in proc.stderr and "results.csv" in proc.stderr, \
        proc.stderr
    assert "Traceback" not in proc.stderr


def test_campaign_report_on_a_garbage_manifest_names_it(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    from ftcosim.cli import main

    (tmp_path / "campaign.json").write_text("{garbage", encoding="utf-8")
    (tmp_path / "plan.json").write_text("[]", encoding="utf-8")
    assert main(["campaign-report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'campaign.json'}: not a campaign file" in err, err
    assert "Expecting property name" in err  # the parser's reason is kept


def test_the_master_alone_finds_the_ssp_loader(tmp_path: Path) -> None:
    """``ftcosim.master.check_scenario`` on an .ssp, in a process that never imported
    ftcosim.ssp: the loader comes from the package's entry points, not from an import of
    the layer above the master (tests/test_architecture.py)."""
    bad = tmp_path / "x.ssp"
    bad.write_bytes(b"\xff\xfe not a zip")
    code = ("import sys\nfrom ftcosim.master import ScenarioError, check_scenario\n"
            "assert 'ftcosim.ssp' not in sys.modules\n"
            "try:\n    check_scenario(sys.argv[1])\nexcept ScenarioError as exc:\n"
            "    print(exc)\n")
    proc = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True,
                          text=True, timeout=60, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.returncode == 0, proc.stderr
    assert "x.ssp: not an SSP archive (not a zip file)" in proc.stdout, proc.stdout
