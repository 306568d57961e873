"""Reproducible FMU and SSP archives: XML text, content-derived GUIDs and deterministic zips.

Standard library only; used by the builds of the project's FMUs and by the scenario exports.
"""

from __future__ import annotations

import hashlib
import io
import uuid
import zipfile
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def serialize_xml(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n' + body + "\n").encode("utf-8")


def set_content_guid(root: ET.Element, sources: Mapping[str, bytes],
                     guid_namespace: uuid.UUID) -> None:
    """Set the GUID to a UUID-5 of a SHA-256 of ``sources`` and of the XML with an empty GUID."""
    root.set("guid", "")
    digest = hashlib.sha256()
    for name in sorted(sources):
        digest.update(name.encode("utf-8") + b"\0" + sources[name] + b"\0")
    digest.update(serialize_xml(root))
    root.set("guid", f"{{{uuid.uuid5(guid_namespace, digest.hexdigest())}}}")


def write_deterministic_zip(entries: Mapping[str, bytes], dest: Path) -> None:
    """Sorted entries, fixed dates, 0644 (0755 under binaries/, and for shared objects)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            executable = name.startswith("binaries/") or name.endswith(".so")
            mode = 0o755 if executable else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, entries[name])
    dest.write_bytes(buffer.getvalue())
