"""The paper's closed loop, 20 s, all five modes: native FMUs against their pythonfmu twins.

F-FDSC, uncompensated and PD agree to 1e-9 rad over the whole run. F-DSC and MB amplify
round-off (the per-step outputs agree to ~1e-14 relative, tests/test_native_twins.py):
they agree to 1e-9 rad up to t = 3 s, and after that the native loop is as far from the
pythonfmu loop as it is from itself with v(0) moved by 1e-12 N.m, which shows that the
divergence is the loop's sensitivity, not a difference of the implementations.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = ("ffdsc", "uncompensated", "pd", "fdsc", "mb")
SENSITIVE = ("fdsc", "mb")
TOL = 1e-9  # rad
EARLY = 3.0  # s


def _run(job: tuple[str, Path, str, dict]) -> tuple[str, dict[str, np.ndarray]]:
    """One 20 s run in a worker process (pythonfmu FMUs keep an interpreter per process)."""
    key, scenario, fmus, sets = job
    from ftcosim.master import run

    res = run(scenario, fmus=fmus, sets=sets)
    return key, {n: res.data[n].copy() for n in ("time", "plant.q[1]", "plant.q[2]")}


@pytest.fixture(scope="module")
def loops(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, np.ndarray]]:
    """Every run of the paper scenarios on this session's builds (both flavours)."""
    from ftcosim.fmubuild.flavours import FLAVOURS, build_flavour

    root = tmp_path_factory.mktemp("loop")
    for flavour in FLAVOURS:
        if flavour.fmi == 2:
            build_flavour(flavour, root)
    scenarios = {}
    for mode in CASES:
        scenarios[mode] = root / f"paper_{mode}.toml"
        scenarios[mode].write_text(
            f'extends = "{ROOT / "scenarios" / f"paper_{mode}.toml"}"\n'
            + "".join(f'[components.{c}]\nfmu = "{root / (c.capitalize() + ".fmu")}"\n'
                      for c in ("reference", "controller", "actuator", "plant")))
    jobs = [(f"{m}-{f}", scenarios[m], f, {}) for m in CASES for f in ("native", "python")]
    jobs += [(f"{m}-perturbed", scenarios[m], "native", {"controller.v0[1]": 1e-12})
             for m in SENSITIVE]
    with ProcessPoolExecutor(max_workers=2,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(pool.map(_run, jobs))


def gap(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> np.ndarray:
    """max over the joints of |q_a - q_b| at each communication point."""
    assert np.array_equal(a["time"], b["time"])
    return np.maximum(np.abs(a["plant.q[1]"] - b["plant.q[1]"]),
                      np.abs(a["plant.q[2]"] - b["plant.q[2]"]))


@pytest.mark.slow
@pytest.mark.parametrize("mode", CASES)
def test_native_loop_matches_pythonfmu_loop(loops, mode: str, record_property) -> None:
    native, python = loops[f"{mode}-native"], loops[f"{mode}-python"]
    assert native["time"][-1] == pytest.approx(20.0)
    d = gap(native, python)
    early = native["time"] <= EARLY
    record_property("max_dq_all", float(d.max()))
    record_property("max_dq_early", float(d[early].max()))
    if mode not in SENSITIVE:
        assert d.max() <= TOL
        return
    assert d[early].max() <= TOL
    late = ~early
    own = gap(native, loops[f"{mode}-perturbed"])  # the loop against itself, v(0) + 1e-12
    record_property("max_dq_perturbed", float(own[late].max()))
    assert own[late].max() > 1e3 * own[early].max()  # the loop does amplify round-off
    assert d[late].max() <= 10.0 * own[late].max()
