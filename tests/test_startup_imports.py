"""Commands that only simulate import only what they use: no matplotlib, no scipy.

matplotlib costs ~0.6 s of start-up; ``run``, ``check``, ``info`` and a campaign's runs
must not pay for it (``plot``, ``reproduce`` and ``campaign-report`` draw, so they may).
Each command runs in a fresh interpreter that prints which of the heavy modules it loaded.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fixtures.scenarios import paper_loop

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "scipy", "pandas")

PROBE = textwrap.dedent("""
    import json, sys
    from ftcosim.cli import main
    try:
        code = main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
    print(json.dumps({"code": code, "loaded": [m for m in HEAVY if m in sys.modules]}))
""").replace("HEAVY", repr(HEAVY))


def probe(*argv: str) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def loop(native_fmus, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("startup")
    paper_loop(folder, native_fmus)
    (folder / "two.toml").write_text(textwrap.dedent("""
        scenario = "loop.toml"
        [experiment]
        stop = 0.01
        [[axes]]
        name = "mode"
        target = "controller.mode"
        values = ["ffdsc", "pd"]
    """))
    return folder


def test_run_imports_no_plotting_library(loop: Path, tmp_path: Path) -> None:
    got = probe("run", str(loop / "loop.toml"), "--stop", "0.01", "--out", str(tmp_path))
    assert got == {"code": 0, "loaded": []}
    assert (tmp_path / "loop.csv").is_file()


def test_check_and_info_import_no_plotting_library(loop: Path, native_fmus) -> None:
    assert probe("check", str(loop / "loop.toml")) == {"code": 0, "loaded": []}
    assert probe("info", str(native_fmus.path("Controller"))) == {"code": 0, "loaded": []}


def test_campaign_runs_import_no_plotting_library(loop: Path, tmp_path: Path) -> None:
    got = probe("campaign", str(loop / "two.toml"), "--workers", "0", "--out",
                str(tmp_path / "c"))
    assert got == {"code": 0, "loaded": []}


def test_plot_does_import_matplotlib(loop: Path, tmp_path: Path) -> None:
    """The probe sees a drawing command's import: the checks above are not vacuous."""
    probe("run", str(loop / "loop.toml"), "--stop", "0.01", "--out", str(tmp_path))
    got = probe("plot", str(tmp_path / "loop.csv"), "--png", str(tmp_path / "p.png"))
    assert got["code"] == 0 and "matplotlib" in got["loaded"]
