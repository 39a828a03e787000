"""What the SSP exporter and loader share: namespaces, media types, schema validation."""
from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

from ftcosim.master.errors import ScenarioError

__all__ = ["NS", "FMU_TYPE", "ANNOTATION_TYPE", "validate_archive"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "ftc": "urn:ftcosim:ssp-annotation:1",
}
for _prefix, _uri in NS.items():
    # libcosim reads the SSD with boost::property_tree: it matches the literal prefixes
    # "ssd:", "ssc:", "ssv:", "osp:", so these exact prefixes must be written.
    ET.register_namespace(_prefix, _uri)

FMU_TYPE = "application/x-fmu-sharedlibrary"
ANNOTATION_TYPE = "org.ftcosim"


def validate_archive(path: Path) -> None:
    """fmpy's SSP reader validates the SSD and every referenced SSV against the schemas."""
    from fmpy.ssp.ssd import read_ssd

    try:
        read_ssd(str(path), validate=True)
    except Exception as exc:  # fmpy raises bare Exception with the schema messages
        # "Failed to validate X:" then one "ERROR (line n, column m): ..." line each: one
        # problem per schema error, so that each is one line of its own.
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        head, *details = lines or [type(exc).__name__]
        raise ScenarioError([f"{path.name}: {head.rstrip(':')}: {d}" for d in details]
                            or f"{path.name}: {head}") from None
