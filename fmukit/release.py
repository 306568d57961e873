"""The project's release: its version and date, defined once (standard library only).

``pyproject.toml`` reads :data:`VERSION` (``[tool.setuptools.dynamic]``); every FMU's
``modelDescription.xml`` carries it (``version``, ``generationTool``) with the generation date
:func:`generation_date`: :data:`DATE`, or the time ``SOURCE_DATE_EPOCH`` gives (the
reproducible-builds convention), so that a build of the same sources is byte-identical.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime

#: the version of the package and of its FMUs
VERSION = "0.1.0"
#: the date of this version (FMI ``generationDateAndTime``, ISO 8601 in UTC)
DATE = "2026-12-22T00:00:00Z"


def generation_date() -> str:
    """The FMUs' ``generationDateAndTime``: ``SOURCE_DATE_EPOCH`` (seconds since 1970, UTC)
    when set, else :data:`DATE`.

    Raises ValueError if ``SOURCE_DATE_EPOCH`` is not a non-negative integer.
    """
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None:
        return DATE
    if not epoch.isdigit():
        raise ValueError(f"SOURCE_DATE_EPOCH = {epoch!r} is not allowed: must be a "
                         "non-negative integer (seconds since 1970-01-01 UTC)")
    return datetime.fromtimestamp(int(epoch), UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
