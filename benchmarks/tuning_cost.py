"""Issue 23 point 4: a tuning evaluation costs no more than a campaign run of the same cases.

Side by side in one invocation, on the four Table 2 cases of tuning/table2_cases.toml
(shortened to --stop seconds) and --points values of the RBF width (4 x points runs each):

* campaign: ``run_campaign`` of a campaign with the same runs (one pool for all of them);
* tuning, one batch: the tuning's evaluator with all points in one batch (a generation of
  differential evolution) on its pool kept across batches;
* tuning, one point per batch: the same points one at a time (the polish), same pool.

Prints wall seconds per run for each, their ratio to the campaign's, and whether the goal
(tuning per run <= campaign per run, 10 % allowed for noise) is met. Writes only into a
temporary folder.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcosim.campaign import run_campaign  # noqa: E402
from ftcosim.tuning.evaluate import Evaluator  # noqa: E402
from ftcosim.tuning.spec import load_tuning  # noqa: E402
from ftcosim.tuning.tune import _prepare_cases  # noqa: E402


def _files(work: Path, stop: float, widths: list[float]) -> tuple[Path, Path]:
    base = ROOT / "scenarios" / "paper_base.toml"
    camp = work / "campaign.toml"
    camp.write_text(f"""scenario = {str(base)!r}
[experiment]
stop = {stop}
[[axes]]
name = "width"
target = "controller.rbf_width"
values = {widths}
[[axes]]
name = "mode"
target = "controller.mode"
values = ["uncompensated", "mb", "fdsc", "ffdsc"]
[metrics]
keep = ["e1_fault_max", "margin_min", "sat_time"]
""")
    cases = work / "cases.toml"
    cases.write_text(camp.read_text().split("[[axes]]\nname = \"width\"")[0] + """[[axes]]
name = "mode"
target = "controller.mode"
values = ["uncompensated", "mb", "fdsc", "ffdsc"]
[metrics]
keep = ["e1_fault_max", "margin_min", "sat_time"]
""")
    tune = work / "tune.toml"
    tune.write_text(f"""campaign = {str(cases)!r}
[[parameters]]
name = "rbf_width"
target = "controller.rbf_width"
low = 1.0
high = 3.0
[objective]
metric = "e1_fault_max"
[budget]
evaluations = 100
""")
    return camp, tune


def _evaluator(tune: Path, work: Path, folder: Path, workers: int) -> Evaluator:
    t = load_tuning(tune, work)
    text, _wiring, limits = _prepare_cases(t, t.campaign, work, "scenario.toml")
    folder.mkdir()
    (folder / "scenario.toml").write_text(text)
    ev = Evaluator(t, t.campaign, t.cases, str(folder / "scenario.toml"), limits,
                   folder / "results.csv", folder / "timings.csv", workers)
    ev.open()
    return ev


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=6.0)
    ap.add_argument("--points", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    widths = [round(1.5 + 0.1 * k, 3) for k in range(args.points)]
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="ftcosim-bench-tune-") as tmp:
        work = Path(tmp)
        camp, tune = _files(work, args.stop, widths)
        runs = 4 * len(widths)
        t0 = time.perf_counter()
        run_campaign(camp, out=work / "campaign", workers=args.workers, progress=False)
        campaign = (time.perf_counter() - t0) / runs
        results = {}
        for label, batches in (("tuning, one batch", [widths]),
                               ("tuning, one point per batch", [[w] for w in widths])):
            ev = _evaluator(tune, work, work / label.replace(" ", "_").replace(",", ""),
                            args.workers)
            t0 = time.perf_counter()
            try:
                for batch in batches:
                    ev.evaluate([{"rbf_width": w} for w in batch], "search", count=False)
            finally:
                ev.close()
            results[label] = (time.perf_counter() - t0) / runs
    print(f"{runs} runs of {args.stop:g} s each way, {args.workers} workers")
    print(f"  campaign (run_campaign):       {campaign:.3f} s wall per run")
    met = True
    for label, per_run in results.items():
        ratio = per_run / campaign
        ok = ratio <= 1.10
        met &= ok
        print(f"  {label + ':':30s} {per_run:.3f} s wall per run, {ratio:.2f} x the campaign's "
              f"({'met' if ok else 'NOT met'})")
    print(f"goal (a tuning evaluation costs no more than a campaign run): "
          f"{'met' if met else 'NOT met'}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
