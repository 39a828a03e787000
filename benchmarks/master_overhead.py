#!/usr/bin/env python3
"""Master overhead on the paper scenario: wall time, time inside FMU calls, the rest.

Runs scenarios/paper.toml (20 s at h = 1 ms unless --stop) three ways:
1. ftcosim, plain: wall time per step.
2. ftcosim, with every hot-path FMI call (set, doStep, get through the slaves' raw ctypes
   calls) timed: time inside the FMUs (including the ctypes call) per step; master
   overhead = the timed run's wall time - FMU time (the timing calls themselves count as
   overhead, so the figure is an upper bound).
3. libcosim (libcosimpy 0.0.6) with the same four FMUs, parameters and connections, in a
   child process, twice: the disturbance on plant.tau_ext applied by an override
   manipulator before every step (libcosim has no signal sources), and held at its t0 value
   with one simulate_until call (libcosim with no Python in its loop).

Goals (issue 3): master overhead <= 15 % of wall, ftcosim >= 2x faster than libcosim, the
whole 20 s run <= 3 s (issue 10's figures: benchmarks/speed.py). Not a timed test: run it
by hand and read the figures.

    python benchmarks/master_overhead.py [--stop 20] [--scenario scenarios/paper.toml]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ftcosim  # noqa: E402
from ftcosim.master.runner import check_scenario, run_wiring  # noqa: E402
from ftcosim.master.slaves import Slave  # noqa: E402


def run_plain(scenario: Path, stop: float) -> tuple[float, float]:
    """(wall, process CPU) time: on a shared machine the CPU time is the steadier figure."""
    t, c = time.perf_counter(), time.process_time()
    ftcosim.run(scenario, stop=stop)
    return time.perf_counter() - t, time.process_time() - c


def run_timed(scenario: Path, stop: float) -> tuple[float, float, int, dict[str, float]]:
    """Wall time and time inside the hot FMI calls, by timing wrappers around them.

    The wrappers replace the slaves' raw calls (``set_call``, ``get_call``, ``step_call``)
    once they are bound, so the compiled loop calls them as it calls the raw functions.
    """
    spent = [0.0]
    calls = [0]
    per: dict[str, float] = {}
    clock = time.perf_counter
    original = Slave.use_clock

    def wrap(slave, call, what):
        fn, args, name = call
        key = f"{slave.name}.{what}"
        per.setdefault(key, 0.0)

        def timed(*a, _fn=fn, _key=key):
            t0 = clock()
            try:
                return _fn(*a)
            finally:
                dt = clock() - t0
                spent[0] += dt
                per[_key] += dt
                calls[0] += 1
        return (timed, args, name)

    def use_clock(self, t_arg, h_arg):
        original(self, t_arg, h_arg)
        self.set_call = wrap(self, self.set_call, "set")
        self.get_call = wrap(self, self.get_call, "get")
        self.step_call = wrap(self, self.step_call, "step")

    Slave.use_clock = use_clock
    try:
        wiring = check_scenario(scenario, stop=stop)
        t = clock()
        run_wiring(wiring)
        wall = clock() - t
    finally:
        Slave.use_clock = original
    return wall, spent[0], calls[0], per


def libcosim_child(job: dict) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    h_ns = round(job["step"] * 1e9)
    execution = CosimExecution.from_step_size(step_size=h_ns)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator=manipulator)
    keep, index = [], {}
    for name, path in job["fmus"].items():
        slave = CosimLocalSlave(fmu_path=path, instance_name=name)
        keep.append(slave)
        index[name] = execution.add_local_slave(local_slave=slave)
    for name, kind, vr, value in job["initial"]:
        setter = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                  "Boolean": execution.boolean_initial_value}[kind]
        if not setter(slave_index=index[name], variable_reference=vr, value=value):
            raise RuntimeError(f"libcosim refused initial value {name} {kind} vr {vr} = "
                               f"{value!r}")
    for (sc, svr), (dc, dvr) in job["connections"]:
        # libcosimpy 0.0.6 returns the C status here (0 = success), not a bool
        if execution.connect_real_variables(index[sc], svr, index[dc], dvr) != 0:
            raise RuntimeError(f"libcosim refused connection {sc}:{svr} -> {dc}:{dvr}")
    n = job["n_steps"]
    plant, ext_vrs, sig = index["plant"], job["ext_vrs"], job["signals"]
    t0 = time.perf_counter()
    if job["constant"]:
        execution.simulate_until(target_time=n * h_ns)
    else:
        for k in range(n):
            t = k * job["step"]
            values = [s["offset"] + s["amplitude"] * math.sin(s["omega"] * t + s["phase"])
                      for s in sig]
            manipulator.slave_real_values(plant, ext_vrs, values)
            execution.step()
    wall = time.perf_counter() - t0
    q = observer.last_real_values(plant, job["q_vrs"])
    return {"wall": wall, "q": q, "time": execution.status().current_time * 1e-9}


def libcosim_run(scenario: Path, stop: float, constant: bool) -> dict:
    wiring = check_scenario(scenario, stop=stop)
    exp = wiring.scenario.experiment
    initial = []
    for comp, settings in wiring.settings.items():
        for var, value in settings:
            if var.type == "Enumeration":
                # libcosimpy 0.0.6 cannot set Enumerations; fine if it is the start value
                if int(var.start) != value:
                    raise SystemExit(f"libcosim cannot set {comp}.{var.name} = {value}")
                continue
            kind = var.type
            initial.append((comp, kind, var.valueReference, value))
    sig = []
    ext_vrs = []
    for port, source in wiring.signals:
        assert port.component == "plant"
        ext_vrs.append(port.var.valueReference)
        sig.append(dict(amplitude=source.amplitude, omega=source.omega, phase=source.phase,
                        offset=source.offset))
        if constant:
            initial.append(("plant", "Real", port.var.valueReference, source(exp.start)))
    q_vrs = [v.valueReference for v in wiring.models["plant"].modelVariables
             if v.name in ("q[1]", "q[2]")]
    job = dict(fmus={n: str(c.fmu) for n, c in wiring.scenario.components.items()},
               step=exp.step, n_steps=math.floor((exp.stop - exp.start) / exp.step + 1e-9),
               initial=initial, constant=constant, signals=sig, ext_vrs=ext_vrs, q_vrs=q_vrs,
               connections=[((s.component, s.var.valueReference),
                             (d.component, d.var.valueReference))
                            for s, d in wiring.connections])
    proc = subprocess.run([sys.executable, __file__, "--child", json.dumps(job)],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"libcosim child failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.toml")
    parser.add_argument("--stop", type=float, default=20.0)
    parser.add_argument("--no-libcosim", action="store_true")
    parser.add_argument("--repeat", type=int, default=1, help="best of N runs")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(libcosim_child(json.loads(args.child))))
        return 0
    wiring = check_scenario(args.scenario, stop=args.stop)
    exp = wiring.scenario.experiment
    n = math.floor((exp.stop - exp.start) / exp.step + 1e-9)
    print(f"{args.scenario.name}: {n} steps of {exp.step:g} s, {exp.algorithm}; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"Python {platform.python_version()}")
    run_plain(args.scenario, min(args.stop, 0.2))  # warm caches, first imports
    wall, cpu = min(run_plain(args.scenario, args.stop) for _ in range(args.repeat))
    timed = min((run_timed(args.scenario, args.stop) for _ in range(args.repeat)),
                key=lambda r: r[0])
    timed_wall, fmu, calls, per = timed
    # From the timed run itself (the machine may be shared): its timing wrappers count as
    # master overhead, so the figure is an upper bound.
    overhead = timed_wall - fmu
    print(f"ftcosim wall            {wall:8.3f} s  {1e6 * wall / n:7.1f} us/step  "
          f"(best of {args.repeat}; CPU {cpu:.3f} s, load {os.getloadavg()[0]:.1f})")
    print(f"timed run wall          {timed_wall:8.3f} s  {1e6 * timed_wall / n:7.1f} us/step")
    print(f"  inside FMU calls      {fmu:8.3f} s  {1e6 * fmu / n:7.1f} us/step  "
          f"({calls / n:.1f} calls/step)")
    print("    per component and call [us/step]: " + ", ".join(
        f"{k} {1e6 * v / n:.0f}" for k, v in sorted(per.items(), key=lambda kv: -kv[1]) if v))
    print(f"  master overhead       {overhead:8.3f} s  {1e6 * overhead / n:7.1f} us/step  "
          f"= {100 * overhead / timed_wall:.1f} % of wall (goal <= 15 %)")
    print(f"  whole run <= 3 s:     {'yes' if wall <= 3.0 else 'no'} ({wall:.2f} s)")
    if args.no_libcosim:
        return 0
    for constant in (False, True):
        lc = libcosim_run(args.scenario, args.stop, constant)
        how = "simulate_until, tau_ext held at t0" if constant else \
            "step() + override manipulator setting tau_ext each step"
        print(f"libcosim wall           {lc['wall']:8.3f} s  {1e6 * lc['wall'] / n:7.1f} "
              f"us/step  ({how}); reached t = {lc['time']:.6g} s")
        print(f"  ftcosim speed-up      {lc['wall'] / wall:8.2f} x (goal >= 2)")
        if not constant:
            res = ftcosim.run(args.scenario, stop=args.stop, algorithm="jacobi")
            dq = max(abs(res["plant.q[1]"][-1] - lc["q"][0]),
                     abs(res["plant.q[2]"][-1] - lc["q"][1]))
            print(f"  max |q(T)| ftcosim Jacobi - libcosim: {dq:.3g} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
