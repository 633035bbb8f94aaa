"""The results database (docs/design.md §7): typed models, the engine and the `Store` API,
through which everything else talks to it. Imports nothing of vgpa's but `paths`, `errors` and
the version."""

from __future__ import annotations

from vgpa_cli.db.engine import DEFAULT_URL, DatabaseError, resolve_url
from vgpa_cli.db.models import RUN_STATUSES, SCHEMA_VERSION
from vgpa_cli.db.store import Store
from vgpa_cli.db.records import EvaluationRecord, RunRecord

__all__ = ["DEFAULT_URL", "DatabaseError", "EvaluationRecord", "RUN_STATUSES", "RunRecord",
           "SCHEMA_VERSION", "Store", "resolve_url"]
