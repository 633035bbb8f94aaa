"""Opening the results database: URL resolution, the engine, the schema version.

- The URL is `--db`, else `VGPA_DB`, else `sqlite:///runs/vgpa.db`; any SQLAlchemy URL works.
- SQLite gets WAL, a busy timeout and foreign keys in a connect listener, so several
  processes (a training run, an eval, a report) can use one file at once.
- `postgresql://…` uses psycopg 3 (the `postgres` extra: `pip install 'vgpa[postgres]'`)
  unless the URL names another driver; a unix socket is `postgresql://user@/db?host=/dir`.
- A SQLite file's folder is made when missing; a path that cannot hold it (a file where the
  folder should be, a folder where the file should be, no permission) is one line. A command
  that only reads (`vgpa report`, `vgpa runs`) opens with `create=False`: a database that is
  not there, or holds no vgpa tables, is one line too, never made empty.
- One engine per (process, URL): a forked worker makes its own instead of sharing the
  parent's connection pool, as SQLAlchemy requires.
- The `meta` table records the schema version. An older database is migrated in place (the
  columns each version added, `models.MIGRATIONS`, by `ALTER TABLE ADD COLUMN`: old rows
  read NULL there); one of a version this vgpa does not know is refused with one line rather
  than read wrongly.
"""

from __future__ import annotations

import importlib.util
import os
import time
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, inspect, select, text, update
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, NoSuchModuleError, SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from vgpa_cli.db.models import MIGRATIONS, SCHEMA_VERSION, Base, Meta
from vgpa_cli.errors import VgpaError
from vgpa_cli.paths import file_fault, os_error_line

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
    # WAL with NORMAL: a commit is in the log when the call returns, so a killed process
    # loses nothing committed (only an OS crash may lose the last ones); FULL's fsync per
    # commit was a training's whole database cost (three commits an episode)
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


def get_engine(url: str | None = None) -> Engine:
    """The engine for `url` in this process, created on first use (tables too)."""
    url = resolve_url(url)
    key = (os.getpid(), url)
    if key in _engines:
        return _engines[key]
    u = parse_url(url)
    kwargs: dict = {}
    if u.get_backend_name() == "sqlite":
        if (path := _sqlite_file(u)) is not None:
            _make_sqlite_folder(path, url)
        kwargs["connect_args"] = {"timeout": BUSY_TIMEOUT_MS / 1000}
    if u.drivername == "postgresql":  # SQLAlchemy's default is psycopg2; ours is psycopg 3
        if importlib.util.find_spec("psycopg") is not None or \
                importlib.util.find_spec("psycopg2") is None:
            u = u.set(drivername="postgresql+psycopg")
    try:
        engine = create_engine(u, **kwargs)
    except (NoSuchModuleError, ArgumentError, ImportError) as e:
        hint = (" (PostgreSQL needs its driver: pip install 'vgpa[postgres]')"
                if u.get_backend_name() == "postgresql" and isinstance(e, ImportError) else "")
        raise DatabaseError(f"cannot use database URL '{url}': {_first_line(e)}{hint}") \
            from None
    if u.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    _engines[key] = engine
    return engine


def _sqlite_file(u: URL) -> Path | None:
    """The file of a SQLite URL (None: in memory)."""
    return Path(u.database) if u.database and u.database != ":memory:" else None


def _make_sqlite_folder(path: Path, url: str) -> None:
    """Make the folder of a SQLite file, or say in one line why it cannot be (a file where
    a folder is needed, a folder where the file is needed, no permission)."""
    fault = file_fault(path)
    if fault is None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            fault = os_error_line(e)
    if fault is not None:
        raise DatabaseError(f"cannot open database '{url}': {fault}")


def _check_exists(url: str) -> None:
    """A reader's database must be there: a mistyped SQLite path would otherwise be made,
    empty, and read as 'no results'."""
    u = parse_url(url)
    path = _sqlite_file(u) if u.get_backend_name() == "sqlite" else None
    if path is not None and not path.is_file():
        why = "it is a folder, not a database file" if path.is_dir() else "no such file"
        raise DatabaseError(f"no database at '{url}': {why} (give --db the URL of an existing "
                            "results database; `vgpa eval` or `vgpa train` makes one)")


def open_database(url: str | None = None, create: bool = True) -> Engine:
    """The engine for `url`, its schema version checked (every time: another process may
    have replaced the file) and its tables created if new. With `create=False` (a command
    that only reads) the database must exist and hold vgpa's tables: nothing is made."""
    url = resolve_url(url)
    if not create:
        _check_exists(url)
    engine = get_engine(url)
    for attempt in range(_CREATE_ATTEMPTS):
        try:
            _prepare(engine, url, create)
            return engine
        except SQLAlchemyError as e:
            # Several workers opening a new database at once (a sweep's first runs) race to
            # create it: the loser sees "table ... already exists" or a duplicate version
            # row. By then the winner has made the schema, so preparing again just checks it.
            if _lost_creation_race(e) and attempt + 1 < _CREATE_ATTEMPTS:
                time.sleep(0.05 * (attempt + 1))
                continue
            _engines.pop((os.getpid(), url), None)
            engine.dispose()
            raise DatabaseError(f"cannot open database '{url}': {_first_line(e)}") from None
    return engine  # pragma: no cover - the loop returns or raises


_CREATE_ATTEMPTS = 5


def _lost_creation_race(e: SQLAlchemyError) -> bool:
    return isinstance(e, IntegrityError) or _already_there(e)


def _already_there(e: SQLAlchemyError) -> bool:
    """Another process made it first: a table, or a column a migration adds."""
    msg = str(getattr(e, "orig", e)).lower()
    return "already exists" in msg or "duplicate column" in msg


def _prepare(engine: Engine, url: str, create: bool = True) -> None:
    """Check the schema version of an existing database (migrating an older one), or
    create the tables (with `create=False`, refuse a database without them)."""
    if not create and not inspect(engine).has_table("meta"):
        tables = sorted(inspect(engine).get_table_names())
        raise DatabaseError(f"'{url}' is not a vgpa results database: " +
                            (f"its tables are {', '.join(tables)}" if tables else "it is empty")
                            + " (give --db the URL of one that `vgpa eval` or `vgpa train` "
                            "wrote)")
    if inspect(engine).has_table("meta"):
        with Session(engine) as s:
            row = s.execute(select(Meta.value).where(Meta.key == "schema_version")).scalar()
        if row is not None and row != str(SCHEMA_VERSION):
            if not _can_migrate(row):
                raise DatabaseError(f"database '{url}' has schema version {row}; this vgpa "
                                    f"uses version {SCHEMA_VERSION} and cannot migrate it "
                                    "(use a new --db, or a vgpa that knows that version)")
            migrate(engine, int(row))
    Base.metadata.create_all(engine)
    with Session(engine) as s, s.begin():
        if s.get(Meta, "schema_version") is None:
            s.add(Meta(key="schema_version", value=str(SCHEMA_VERSION)))


def _can_migrate(version: str) -> bool:
    """An older version whose every later version's changes are known."""
    return (version.isdigit() and int(version) < SCHEMA_VERSION
            and all(v in MIGRATIONS for v in range(int(version) + 1, SCHEMA_VERSION + 1)))


def migrate(engine: Engine, version: int) -> None:
    """Bring a database of schema `version` to `SCHEMA_VERSION`: add the columns of every
    later version, then record the new version. Safe to run by several processes at once:
    a column another one added first is left as it is."""
    for v in range(version + 1, SCHEMA_VERSION + 1):
        for table, column, sql_type in MIGRATIONS[v]:
            if column in {c["name"] for c in inspect(engine).get_columns(table)}:
                continue
            try:
                with engine.begin() as conn:
                    conn.execute(text(f"ALTER TABLE {table} ADD COLUMN {column} {sql_type}"))
            except SQLAlchemyError as e:
                if not _already_there(e):
                    raise
    with engine.begin() as conn:
        conn.execute(update(Meta).where(Meta.key == "schema_version")
                     .values(value=str(SCHEMA_VERSION)))


def checkpoint(url: str) -> None:
    """A SQLite database's write-ahead log folded into its file (and the log emptied), so
    the file alone holds every row: what a committed database needs. Other databases: no-op."""
    engine = get_engine(resolve_url(url))
    if engine.dialect.name == "sqlite":
        with engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")


def sessionmaker_for(url: str | None = None, create: bool = True) -> sessionmaker[Session]:
    return sessionmaker(open_database(url, create), expire_on_commit=False)


def _first_line(e: BaseException) -> str:
    msg = str(getattr(e, "orig", None) or e).strip()
    return msg.splitlines()[0] if msg else type(e).__name__
