"""Checks the apps make before any long work starts, each naming the offending key."""

from __future__ import annotations

import tempfile
from pathlib import Path

from optionrl.apps.schema import ConfigError


def _not_writable(path: Path) -> str | None:
    """Why directory ``path`` cannot be created or written (None if it can): it is created if
    needed and proved writable with a probe file. (``os.access`` is no proof: it says yes to
    root on a read-only mount's directories only sometimes, and never sees a full disk's
    quota.)"""
    if path.exists() and not path.is_dir():
        return "is a file, not a directory"
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write_probe_"):
            pass
    except OSError as err:
        return f"is not writable ({err.strerror or err})"
    return None


def ensure_writable_dir(path: str | Path, key: str) -> Path:
    """Create directory ``path`` if needed and prove it writable; else a ``ConfigError`` naming
    ``key``."""
    path = Path(path)
    if reason := _not_writable(path):
        raise ConfigError(f"{key}={path} {reason}; choose another {key}")
    return path


def ensure_writable_file(path: str | Path, key: str) -> Path:
    """``path`` may be written as a file: not a directory, and its directory is writable."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(
            f"{key}={path} is a directory; give the path of the file to write, e.g. "
            f"{key}={path / 'metrics.json'}"
        )
    if reason := _not_writable(path.parent):
        raise ConfigError(
            f"{key}={path} cannot be written: its directory {path.parent} {reason}; choose "
            f"another {key}"
        )
    return path
