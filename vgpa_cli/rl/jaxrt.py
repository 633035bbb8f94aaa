"""The one place the learners' JAX is imported and set up: its threads and its compiled code.

Every gradient step of the project runs as compiled XLA (`rl.fast`), because on this CPU the
same networks' eager torch update costs 2.3–4.4× the jitted one (docs/decisions/
performance.md). Two settings must be made before JAX first starts its CPU backend, so
nothing else imports `jax` directly:

- **threads.** `VGPA_LEARNER_THREADS` (default: `machine.cores()`) is XLA's intra-op
  thread pool: 1 makes every update single-threaded (the benchmark's one-thread row), more
  lets a 256-unit product use both cores while no trial runs.
- **the compilation cache.** An update is compiled once per network shape and step bucket
  (`rl.fast.bucket`); the compiled code is kept on disk (`VGPA_JAX_CACHE`, default
  `~/.cache/vgpa/jax`; `off` disables it) so a second training, test or benchmark process
  starts without compiling again.

A forked trial worker (`evaluation.parallel`) never touches JAX: it acts through the torch
actors that `rl.fast` keeps equal to the compiled state, so the fork warning JAX raises is
silenced here for those workers.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

THREADS_ENV = "VGPA_LEARNER_THREADS"
CACHE_ENV = "VGPA_JAX_CACHE"

_jax: Any = None


def learner_threads() -> int:
    """The learner's XLA threads: `VGPA_LEARNER_THREADS`, else one per core."""
    from vgpa_cli.machine import cores

    value = os.environ.get(THREADS_ENV, "").strip()
    return max(1, int(value)) if value else cores()


def _xla_flags(threads: int) -> str:
    flags = os.environ.get("XLA_FLAGS", "")
    if "intra_op_parallelism_threads" in flags:  # the caller chose: keep it
        return flags
    extra = f"--xla_cpu_multi_thread_eigen={'true' if threads > 1 else 'false'} " \
            f"intra_op_parallelism_threads={threads}"
    return f"{flags} {extra}".strip()


def jax() -> Any:
    """`jax`, configured on first use (CPU only, 32-bit floats, the threads, the cache)."""
    global _jax
    if _jax is not None:
        return _jax
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ["XLA_FLAGS"] = _xla_flags(learner_threads())
    warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
    import jax as _j

    cache = os.environ.get(CACHE_ENV, str(Path.home() / ".cache" / "vgpa" / "jax"))
    if cache.strip().lower() not in ("", "off", "0", "none"):
        try:
            Path(cache).mkdir(parents=True, exist_ok=True)
            _j.config.update("jax_compilation_cache_dir", cache)
            _j.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
            _j.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        except OSError:  # a read-only home: compile in every process instead
            pass
    _jax = _j
    return _j


class _Lazy:
    """A JAX module imported (and `jax()` configured) at its first attribute access, so a
    module can name `jnp` at its top without importing JAX until an update is traced."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: Any = None

    def __getattr__(self, attr: str) -> Any:
        if self._module is None:
            import importlib

            jax()
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)


jnp: Any = _Lazy("jax.numpy")
lax: Any = _Lazy("jax.lax")
jrandom: Any = _Lazy("jax.random")
