"""Opening the results database: URL resolution, the engine, the schema version.

- The URL is `--db`, else `VGPA_DB`, else `sqlite:///runs/vgpa.db`; any SQLAlchemy URL works.
- SQLite gets WAL, a busy timeout and foreign keys in a connect listener, so several
  processes (a training run, an eval, a report) can use one file at once.
- One engine per (process, URL): a forked worker makes its own instead of sharing the
  parent's connection pool, as SQLAlchemy requires.
- The `meta` table records the schema version; a database of another version is refused
  with one line rather than read wrongly.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, inspect, select
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, NoSuchModuleError, SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from vgpa_cli.db.models import SCHEMA_VERSION, Base, Meta
from vgpa_cli.errors import VgpaError

DEFAULT_URL = "sqlite:///runs/vgpa.db"
BUSY_TIMEOUT_MS = 30_000

_engines: dict[tuple[int, str], Engine] = {}


class DatabaseError(VgpaError):
    """The database cannot be opened or is of another schema version."""


def resolve_url(url: str | None = None) -> str:
    """The URL to use: the argument, else `VGPA_DB`, else the default SQLite file."""
    return url or os.environ.get("VGPA_DB") or DEFAULT_URL


def parse_url(url: str) -> URL:
    try:
        return make_url(url)
    except ArgumentError:
        raise DatabaseError(f"bad database URL '{url}' (expected e.g. sqlite:///runs/vgpa.db "
                            "or postgresql://user@host/db)") from None


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    cur.execute("PRAGMA journal_mode=WAL")
    cur.close()


def get_engine(url: str | None = None) -> Engine:
    """The engine for `url` in this process, created on first use (tables too)."""
    text = resolve_url(url)
    key = (os.getpid(), text)
    if key in _engines:
        return _engines[key]
    u = parse_url(text)
    kwargs: dict = {}
    if u.get_backend_name() == "sqlite":
        if u.database and u.database != ":memory:":
            Path(u.database).parent.mkdir(parents=True, exist_ok=True)
        kwargs["connect_args"] = {"timeout": BUSY_TIMEOUT_MS / 1000}
    try:
        engine = create_engine(u, **kwargs)
    except (NoSuchModuleError, ArgumentError, ImportError) as e:
        raise DatabaseError(f"cannot use database URL '{text}': {_first_line(e)}") from None
    if u.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    _engines[key] = engine
    return engine


def open_database(url: str | None = None) -> Engine:
    """The engine for `url`, its schema version checked (every time: another process may
    have replaced the file) and its tables created if new."""
    text = resolve_url(url)
    engine = get_engine(text)
    for attempt in range(_CREATE_ATTEMPTS):
        try:
            _prepare(engine, text)
            return engine
        except SQLAlchemyError as e:
            # Several workers opening a new database at once (a sweep's first runs) race to
            # create it: the loser sees "table ... already exists" or a duplicate version
            # row. By then the winner has made the schema, so preparing again just checks it.
            if _lost_creation_race(e) and attempt + 1 < _CREATE_ATTEMPTS:
                time.sleep(0.05 * (attempt + 1))
                continue
            _engines.pop((os.getpid(), text), None)
            engine.dispose()
            raise DatabaseError(f"cannot open database '{text}': {_first_line(e)}") from None
    return engine  # pragma: no cover - the loop returns or raises


_CREATE_ATTEMPTS = 5


def _lost_creation_race(e: SQLAlchemyError) -> bool:
    return isinstance(e, IntegrityError) or "already exists" in str(getattr(e, "orig", e))


def _prepare(engine: Engine, text: str) -> None:
    """Check the schema version of an existing database, or create the tables."""
    if inspect(engine).has_table("meta"):
        with Session(engine) as s:
            row = s.execute(select(Meta.value).where(Meta.key == "schema_version")).scalar()
        if row is not None and row != str(SCHEMA_VERSION):
            raise DatabaseError(f"database '{text}' has schema version {row}; this vgpa "
                                f"uses version {SCHEMA_VERSION} (use a new --db or migrate)")
    Base.metadata.create_all(engine)
    with Session(engine) as s, s.begin():
        if s.get(Meta, "schema_version") is None:
            s.add(Meta(key="schema_version", value=str(SCHEMA_VERSION)))


def sessionmaker_for(url: str | None = None) -> sessionmaker[Session]:
    return sessionmaker(open_database(url), expire_on_commit=False)


def _first_line(e: BaseException) -> str:
    msg = str(getattr(e, "orig", None) or e).strip()
    return msg.splitlines()[0] if msg else type(e).__name__
