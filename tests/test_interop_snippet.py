"""docs/interop.md's libcosim snippet, run as written on an SSP export of the paper loop:
it runs, and libcosim prints only warnings (at its default level: 197 debug lines)."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures.scenarios import paper_loop

ROOT = Path(__file__).resolve().parents[1]


def _snippet() -> str:
    text = (ROOT / "docs" / "interop.md").read_text(encoding="utf-8")
    section = text.split("## libcosim and ftcosim on the same SSP", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S)[1]


def test_the_libcosim_snippet_runs_quietly(native_fmus, tmp_path: Path) -> None:
    pytest.importorskip("libcosimpy")
    loop = paper_loop(tmp_path, native_fmus)
    (tmp_path / "out").mkdir()
    export = subprocess.run([sys.executable, "-m", "ftcosim", "export-ssp", str(loop), "-o",
                             "out/paper.ssp"], cwd=tmp_path, capture_output=True, text=True,
                            timeout=300)
    assert export.returncode == 0, export.stderr
    code = _snippet() + "print(f'q1 = {q1!r}')\n"
    # A child process: a crash in libcosim's C++ fails this test, not the session.
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert re.fullmatch(r"q1 = 0\.8\d+", lines[-1]), lines[-1]  # q1(1 s) of the loop
    logged = lines[:-1]
    assert logged and all("] [warning] " in line for line in logged), logged
    assert len(logged) == 7
