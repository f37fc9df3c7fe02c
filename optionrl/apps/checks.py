"""Checks the apps make before any long work starts, each naming the offending key."""

from __future__ import annotations

import tempfile
from pathlib import Path

from optionrl.apps.schema import ConfigError


def ensure_writable_dir(path: str | Path, key: str) -> Path:
    """Create directory ``path`` if needed and prove it writable with a probe file; else a
    ``ConfigError`` naming ``key``. (``os.access`` is no proof: it says yes to root on a
    read-only mount's directories only sometimes, and never sees a full disk's quota.)"""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{key}={path} is a file, not a directory; choose a directory path")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write_probe_"):
            pass
    except OSError as err:
        raise ConfigError(
            f"{key}={path} is not writable ({err.strerror or err}); choose another {key}"
        ) from err
    return path


def ensure_writable_file(path: str | Path, key: str) -> Path:
    """``path`` may be written as a file: not a directory, and its directory is writable."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(
            f"{key}={path} is a directory; give the path of the file to write, e.g. "
            f"{key}={path / 'metrics.json'}"
        )
    ensure_writable_dir(path.parent, f"the directory of {key}")
    return path
