"""The results database (DESIGN §7): typed models, the engine, and the `Store` API.

Everything outside this package talks to the database only through `Store`.
"""

from __future__ import annotations

from vgpa_cli.db.engine import DEFAULT_URL, DatabaseError, resolve_url
from vgpa_cli.db.models import RUN_STATUSES, SCHEMA_VERSION
from vgpa_cli.db.store import EvaluationRecord, RunRecord, Store

__all__ = ["DEFAULT_URL", "DatabaseError", "EvaluationRecord", "RUN_STATUSES", "RunRecord",
           "SCHEMA_VERSION", "Store", "resolve_url"]
