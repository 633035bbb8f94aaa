"""A throwaway PostgreSQL server for the tests: `initdb` into a temporary directory, `pg_ctl`
listening on a unix socket only (no TCP port, so parallel test runs never clash), stopped and
deleted afterwards.

The server binaries are looked up on PATH, then in /usr/lib/postgresql/*/bin (Debian's
place, newest version first). PostgreSQL refuses to run as root: as root the server runs as
the `postgres` user (else `nobody`) through `runuser`, in a directory handed to that user.
Tests using it skip, saying why, only where no server binaries exist.
"""

from __future__ import annotations

import itertools
import os
import pwd
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

USER = "vgpa"
"""The database superuser initdb creates (trust authentication on the socket)."""


def server_binaries() -> Path | None:
    """The folder holding `initdb` and `pg_ctl`, or None."""
    found = [shutil.which(n) for n in ("initdb", "pg_ctl")]
    if all(found):
        return Path(found[0]).resolve().parent  # type: ignore[arg-type]
    candidates = sorted(Path("/usr/lib/postgresql").glob("*/bin"),
                        key=lambda p: _version(p.parent.name), reverse=True)
    for d in candidates:
        if (d / "initdb").is_file() and (d / "pg_ctl").is_file():
            return d
    return None


def _version(name: str) -> tuple[int, ...]:
    return tuple(int(x) for x in name.split(".") if x.isdigit())


def run_as() -> str | None:
    """The OS user to run the server as: None (ourselves) unless we are root."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            continue
    raise RuntimeError("running as root, and neither a 'postgres' nor a 'nobody' user exists "
                       "to run the PostgreSQL server as (initdb refuses root)")


@dataclass
class PgServer:
    root: Path
    bindir: Path
    user: str | None
    _names: itertools.count = field(default_factory=lambda: itertools.count(1))

    @property
    def socket_dir(self) -> Path:
        return self.root / "sock"

    def _cmd(self, *args: str) -> list[str]:
        return (["runuser", "-u", self.user, "--"] if self.user else []) + list(args)

    def start(self) -> None:
        data = self.root / "data"
        self.socket_dir.mkdir(parents=True)
        if self.user:
            info = pwd.getpwnam(self.user)
            for p in (self.root, self.socket_dir):
                os.chown(p, info.pw_uid, info.pw_gid)
            self.root.chmod(0o755)
        subprocess.run(self._cmd(str(self.bindir / "initdb"), "-D", str(data), "-U", USER,
                                 "--auth=trust", "-E", "UTF8", "--no-sync"),
                       check=True, capture_output=True, text=True)
        opts = (f"-c listen_addresses='' -k {self.socket_dir} -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c max_connections=40")
        subprocess.run(self._cmd(str(self.bindir / "pg_ctl"), "-D", str(data), "-o", opts,
                                 "-l", str(self.root / "server.log"), "-w", "-t", "60",
                                 "start"),
                       check=True, capture_output=True, text=True)

    def stop(self) -> None:
        subprocess.run(self._cmd(str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"),
                                 "-m", "immediate", "-w", "stop"), capture_output=True)
        shutil.rmtree(self.root, ignore_errors=True)

    def new_database(self) -> str:
        """A fresh, empty database; its SQLAlchemy URL (a plain `postgresql://`, as users
        write it)."""
        import psycopg

        name = f"vgpa_test_{next(self._names)}"
        with psycopg.connect(host=str(self.socket_dir), user=USER, dbname="postgres",
                             autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return f"postgresql://{USER}@/{name}?host={self.socket_dir}"


def start_server() -> PgServer:
    bindir = server_binaries()
    assert bindir is not None
    server = PgServer(Path(tempfile.mkdtemp(prefix="vgpa-pg-")), bindir, run_as())
    try:
        server.start()
    except subprocess.CalledProcessError as e:
        log = server.root / "server.log"
        detail = (e.stderr or "") + (log.read_text() if log.is_file() else "")
        server.stop()
        raise RuntimeError(f"could not start PostgreSQL: {detail.strip()[-2000:]}") from None
    return server
