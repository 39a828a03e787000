"""The four builds of every component and where each lives under ``fmus/``.

Native C FMUs are what scenarios use (``fmus/<Name>.fmu``, FMI 3.0 in ``fmus/fmi3/``);
the pythonfmu FMUs of the same components sit in ``fmus/python/`` (FMI 3.0 in
``fmus/python/fmi3/``), so a scenario runs on them by looking one folder down
(``ftcosim run --fmus python``, see :func:`ftcosim.master.overrides.flavour_path`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["Flavour", "FLAVOURS", "build_flavour", "is_stale_flavour"]


@dataclass(frozen=True)
class Flavour:
    kind: str       # "native" or "python"
    fmi: int        # 2 or 3
    folder: str     # below the fmus/ root

    def dest(self, root: Path) -> Path:
        return Path(root) / self.folder if self.folder else Path(root)


FLAVOURS = (Flavour("native", 2, ""), Flavour("native", 3, "fmi3"),
            Flavour("python", 2, "python"), Flavour("python", 3, "python/fmi3"))


def build_flavour(flavour: Flavour, root: Path, names: list[str] | None = None,
                  only_stale: bool = False) -> list[Path]:
    """Build the named components (default: all) in ``flavour`` under ``root``."""
    dest = flavour.dest(root)
    if flavour.kind == "native":
        from ftcosim.fmubuild.native import build_native_all

        return build_native_all(dest, names, fmi=flavour.fmi, only_stale=only_stale)
    if flavour.fmi == 3:
        from ftcosim.fmubuild.build3 import build3_all

        return build3_all(dest, names, only_stale=only_stale)
    from ftcosim.fmubuild.build import build_all

    return build_all(dest, names, only_stale=only_stale)


def is_stale_flavour(flavour: Flavour, name: str, root: Path) -> bool:
    """True when ``name`` of ``flavour`` under ``root`` is missing or built from other sources."""
    dest = flavour.dest(root)
    if flavour.kind == "native":
        from ftcosim.fmubuild.native import is_stale_native

        return is_stale_native(name, dest, flavour.fmi)
    if flavour.fmi == 3:
        from ftcosim.fmubuild.build3 import is_stale3

        return is_stale3(name, dest)
    from ftcosim.fmubuild.build import is_stale

    return is_stale(name, dest)

