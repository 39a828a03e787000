"""No crash at exit after a failed or interrupted run (issue 11 point 1).

The corpus once ended 1-4 cases in each pass with ``corrupted double-linked list`` (SIGABRT)
after the right error had been printed: pythonfmu FMUs called after Fatal, and their
libraries unloaded while Python objects they made were alive. Each error case here runs
50 times in one process (every run loads, fails and frees its FMUs, so damage would pile
up and show at the latest at interpreter exit) and a few times in fresh processes, on the
native FMUs and on the pythonfmu twins; every process must exit with the case's code and
print nothing of a crash.

The cause, found with valgrind: pythonfmu 0.7.0's libraries release a static shared_ptr a
second time in their ELF destructor, after exit() destroyed it (a use-after-free in every
process that instantiated a pythonfmu FMU, fatal when the freed block was reused). Processes
that loaded one end through ``ftcosim.master.exit_code`` (see ftcosim/master/process_exit.py);
the drivers here end that way too, as the ``ftcosim`` command does.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fixtures.scenarios import paper_loop

ROOT = Path(__file__).resolve().parents[1]
REPEAT = 50
FRESH = 3
CRASH_SIGNS = ("corrupted", "double free", "Segmentation", "Fatal Python error", "Traceback",
               "Aborted", "free():", "malloc")

#: case -> (scenario text after the loop's components, extra argv, expected exit code)
CASES = {
    "event overflow": ("""
        [[events]]
        target = "plant.tau[1]"
        action = "scale"
        value = 1e308
        start = 0.1
        stop = 0.2
    """, [], 1),
    "FMU refuses a parameter": ("""
        [components.plant.parameters]
        m1 = 0.0  # within the declared min (0), refused by the model (m1 > 0)
    """, [], 2),  # the FMU refused its set-up: bad input
    "FMU raises mid-run (Fatal)": ("""
        [components.fail]
        fmu = "{mocks}/Fail.fmu"
        parameters = { mode = 2, fail_time = 0.1 }
        [connections]
        "plant.q[1]" = "fail.u"
    """, [], 1),
    "out is a file": ("", ["--out", "{tmp}/a_file"], 2),
    "file size limit": ("", ["--limit-fsize"], 1),
    "interrupted": ("", ["--interrupt"], 130),
}

DRIVER = textwrap.dedent(r"""
    import json, os, resource, signal, sys
    from ftcosim import cli
    from ftcosim.master import runner

    scenario, tmp, repeat, extra = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
    interrupt = "--interrupt" in extra
    fsize = "--limit-fsize" in extra
    extra = [a.replace("{tmp}", tmp) for a in extra if a not in ("--interrupt",
                                                                 "--limit-fsize")]
    if interrupt:  # SIGINT from inside the run, at step 100: the real handler path
        real = runner.run_wiring

        def signalled(wiring, **kw):
            def progress(k, n):
                if k >= 100:
                    os.kill(os.getpid(), signal.SIGINT)
            return real(wiring, **{**kw, "progress": progress})

        runner.run_wiring = signalled
    if fsize:
        cli.main(["run", scenario, "--stop", "0.01", "--out", tmp + "/warm"])  # extract FMUs
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit: EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
    codes = []
    for i in range(repeat):
        args = ["run", scenario, "--out", f"{tmp}/o{i}"] + extra
        codes.append(cli.main(args))
    print(json.dumps(codes))
    from ftcosim.master import exit_code  # how the ftcosim command ends (ftcosim._entry)
    sys.exit(exit_code(0))
""")


@pytest.fixture(scope="module", params=["native", "python"])
def loop(request, tmp_path_factory) -> tuple[str, Path]:
    fmus = request.getfixturevalue(f"{request.param}_fmus")
    folder = tmp_path_factory.mktemp(f"exitloop_{request.param}")
    paper_loop(folder, fmus, "paper_ffdsc.toml", ["[experiment]", "stop = 0.3"])
    return request.param, folder


def _scenario(folder: Path, case: str, mocks: Path) -> Path:
    text, _extra, _code = CASES[case]
    path = folder / f"{''.join(c if c.isalnum() else '_' for c in case)}.toml"
    path.write_text('extends = "loop.toml"\n' + textwrap.dedent(text).replace(
        "{mocks}", str(mocks)))
    return path


def _crash_free(done: subprocess.CompletedProcess) -> None:
    assert done.returncode >= 0, f"killed by signal {-done.returncode}: {done.stderr[-2000:]}"
    for sign in CRASH_SIGNS:
        assert sign not in done.stderr, done.stderr[-2000:]


@pytest.mark.parametrize("case", list(CASES))
def test_error_case_repeated_never_crashes(loop, case, tmp_path, mocks):
    _flavour, folder = loop
    scenario = _scenario(folder, case, mocks)
    _text, extra, code = CASES[case]
    if case == "out is a file":
        (tmp_path / "a_file").write_text("not a folder\n")

    def in_one_process() -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", DRIVER, str(scenario), str(tmp_path),
                               str(REPEAT), *extra], capture_output=True, text=True,
                              cwd=tmp_path, timeout=900)

    def fresh(i: int) -> subprocess.CompletedProcess:
        if "--interrupt" in extra or "--limit-fsize" in extra:  # need the driver's set-up
            return subprocess.run([sys.executable, "-c", DRIVER, str(scenario),
                                   str(tmp_path / f"f{i}"), "1", *extra],
                                  capture_output=True, text=True, cwd=tmp_path, timeout=900)
        args = [a.replace("{tmp}", str(tmp_path)) for a in extra]
        return subprocess.run([str(Path(sys.executable).parent / "ftcosim"), "run",
                               str(scenario), "--out", str(tmp_path / f"f{i}"), *args],
                              capture_output=True, text=True, cwd=tmp_path, timeout=900)

    with ThreadPoolExecutor(2) as pool:
        many = pool.submit(in_one_process)
        singles = list(pool.map(fresh, range(FRESH)))
        many = many.result()
    _crash_free(many)
    assert many.returncode == 0, many.stderr[-2000:]
    codes = json.loads(many.stdout.strip().splitlines()[-1])
    want = code
    assert codes == [want] * REPEAT, many.stderr[-2000:]
    for done in singles:
        _crash_free(done)
        assert done.returncode in ((want,) if "--interrupt" not in extra and
                                   "--limit-fsize" not in extra else (0,)), done.stderr
