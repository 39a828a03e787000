"""A campaign's results folder: the lock, the checks before the first write, atomic commits.

One campaign at a time writes a folder (:class:`FolderLock`), and every check of the folder
happens before the first write into it (:func:`check_folder`), so a refused call leaves it
as it was; :func:`commit` writes the derived scenario, ``campaign.json`` and ``plan.json``
atomically, so a kill never leaves a cut file the next start could not read.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # Windows has no flock: campaigns run there, only without the folder lock
    fcntl = None  # type: ignore[assignment]

from ftcosim.campaign.metrics import MetricSpec
from ftcosim.campaign.spec import (
    LOCK,
    MANIFEST,
    PLAN,
    SCENARIO,
    Campaign,
    derived_scenario,
)
from ftcosim.campaign.table import RESULTS, CampaignError

__all__ = ["Checked", "FolderLock", "campaign_fingerprint", "check_folder", "commit",
           "model_defaults", "open_folder", "prepare", "remove_if_empty", "write_atomic"]


def model_defaults(wiring: Any, spec: MetricSpec) -> tuple[float, ...]:
    """The limits' defaults (u_M_i) from the model descriptions: () when the limit is
    numbers or no kept metric reads it (the runs look none up then)."""
    if not isinstance(spec.limit, str) or not spec.needs("limit"):
        return ()
    out = []
    for i in range(1, spec.joints + 1):
        comp, _, var = spec.signal("limit", i).partition(".")
        md = wiring.models.get(comp)
        sv = next((v for v in md.modelVariables if v.name == var), None) if md else None
        if sv is None or sv.start is None:
            raise CampaignError(f"[metrics] limit {comp}.{var}: no such parameter with a start "
                                "value; give limit = [numbers] instead")
        out.append(float(sv.start))
    return tuple(out)


def campaign_fingerprint(c: Campaign, scenario: Path, wiring: Any) -> str:
    """Everything but the runs' own settings that decides the numbers in the table."""
    from ftcosim.master import load_scenario

    # The derived scenario without any run's settings (the check ran with run 0's).
    doc = {"scenario": load_scenario(scenario).resolved, "fixed": c.fixed,
           "metrics": vars(c.metrics),
           "fmus": sorted((n, md.guid) for n, md in wiring.models.items())}
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class FolderLock:
    """An exclusive advisory lock on ``folder/campaign.lock`` while one campaign writes it.

    ``flock`` without waiting: a second campaign on the folder is refused at once, with the
    holder's pid (written into the file). The kernel drops the lock when its process dies,
    so the file a killed campaign leaves behind blocks nobody. The holder removes the file
    before it lets go, and an acquirer keeps a lock only if the file it locked is still the
    one at that path: otherwise a campaign that opened the file just before its removal
    and one that created the next file could both believe they hold the folder.
    """

    def __init__(self, folder: Path):
        self.folder = folder
        self.path = folder / LOCK
        self.fd: int | None = None

    def _holder(self, fd: int) -> str:
        try:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        except OSError:
            text = ""
        return f"pid {text}" if text.isdigit() else "pid unknown"

    def acquire(self) -> None:
        """Take the lock or raise CampaignError; creates nothing else in the folder."""
        if fcntl is None:
            return
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise CampaignError(f"{self.path}: cannot create the campaign's lock file: "
                                    f"{exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                raise CampaignError(f"{self.folder}: another campaign ({holder}) is writing "
                                    "this folder; wait for it to end or use another --out "
                                    "folder") from None
            except OSError as exc:
                # A file system without flock (some network mounts): run unguarded rather
                # than not at all.
                os.close(fd)
                logging.getLogger("ftcosim").warning(
                    "%s: cannot lock (%s); nothing stops a second campaign on this folder",
                    self.path, exc.strerror)
                return
            if self._is_ours(fd):
                break
            os.close(fd)  # locked a file that was just removed: try the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self.fd = fd

    def _is_ours(self, fd: int) -> bool:
        try:
            here, ours = os.stat(self.path), os.fstat(fd)
        except FileNotFoundError:
            return False
        return (here.st_dev, here.st_ino) == (ours.st_dev, ours.st_ino)

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if self._is_ours(self.fd):
                os.unlink(self.path)  # while still locked: see the class docstring
        finally:
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@dataclass
class Checked:
    """What the checks of :func:`check_folder` found, for :func:`commit` to write."""

    scenario: str  # the derived scenario's text
    fingerprint: str
    defaults: tuple[float, ...]  # limit defaults from the model descriptions
    fmus: list[str]


def manifest_fingerprint(manifest: Path) -> Any:
    try:
        return json.loads(manifest.read_text(encoding="utf-8")).get("fingerprint")
    except (OSError, ValueError, AttributeError) as exc:
        raise CampaignError(f"{manifest}: unreadable ({exc}); use another --out folder or "
                            "delete it") from None


def check_folder(c: Campaign, out: Path, work: Path) -> Checked:
    """Check the derived scenario (written into ``work``) with run 0's settings, guard
    against mixing campaigns in ``out``; writes nothing into ``out``."""
    from ftcosim.master import check_scenario

    text = derived_scenario(c)
    # Same name as in the folder, so that messages read the same; its only path (extends)
    # is absolute, so the folder it is checked from cannot change the result.
    trial = work / SCENARIO
    trial.write_text(text, encoding="utf-8")
    wiring = check_scenario(trial, sets=c.runs[0].sets if c.runs else None)
    fingerprint = campaign_fingerprint(c, trial, wiring)
    manifest = out / MANIFEST
    if manifest.is_file() and (out / RESULTS).is_file():
        if manifest_fingerprint(manifest) != fingerprint:
            raise CampaignError(f"{out} holds results of another campaign definition (base "
                                "scenario, FMUs, fixed settings or metrics changed); use "
                                "another --out folder or delete it")
    return Checked(text, fingerprint, model_defaults(wiring, c.metrics),
                   [str(comp.fmu) for comp in wiring.scenario.components.values()])


def write_atomic(path: Path, text: str) -> None:
    """A kill mid-write must not leave a cut manifest: the next start could not read it."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def commit(c: Campaign, out: Path, checked: Checked) -> str:
    """Write the derived scenario, ``campaign.json`` and ``plan.json``; the scenario's path."""
    from ftcosim._version import __version__

    scenario = out / SCENARIO
    write_atomic(scenario, checked.scenario)
    info = {"campaign": str(c.path), "description": c.description, "scenario": str(c.scenario),
            "experiment": c.experiment, "fixed": c.fixed, "seed": c.seed, "samples": c.samples,
            "runs": len(c.runs), "fingerprint": checked.fingerprint, "ftcosim": __version__,
            "variables": [{"name": v.name, "kind": v.kind, "targets": list(v.targets),
                           "plus": v.plus, "levels": len(v.values) if v.kind == "grid" else None}
                          for v in c.variables],
            "metrics": {"keep": list(c.metrics.keep), "saturation": c.metrics.saturation,
                        "settle_time": c.metrics.settle_time}, "report": c.report}
    write_atomic(out / MANIFEST, json.dumps(info, indent=2) + "\n")
    plan = [{"index": r.index, "id": r.id, "values": r.values, "sets": r.sets} for r in c.runs]
    write_atomic(out / PLAN, json.dumps(plan, indent=1) + "\n")
    return str(scenario)


def prepare(c: Campaign, out: Path) -> tuple[str, tuple[float, ...], list[str]]:
    """Check and write the folder without the lock (benchmarks that execute runs by hand).

    Returns the derived scenario's path, the limit defaults and the files workers must see.
    """
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ftcosim-campaign-") as work:
        checked = check_folder(c, out, Path(work))
    scenario = commit(c, out, checked)
    return scenario, checked.defaults, [scenario, str(c.scenario), *checked.fmus]


def open_folder(folder: Path) -> tuple[FolderLock, bool]:
    """Create the folder if needed and lock it; (lock, whether the folder was created)."""
    if folder.exists() and not folder.is_dir():
        raise CampaignError(f"{folder}: --out must be a folder; this is a file")
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CampaignError(f"{folder}: cannot create the results folder: "
                            f"{exc.strerror}") from None
    lock = FolderLock(folder)
    try:
        lock.acquire()
    except BaseException:
        if created:
            remove_if_empty(folder)
        raise
    return lock, created


def remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()  # only an empty folder: a refused call leaves no trace
    except OSError:
        pass
