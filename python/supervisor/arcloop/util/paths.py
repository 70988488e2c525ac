"""Where the repository's files are (config/, urdf/, the daemon), for a source checkout."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
CONFIG_DIR = REPO / "config"
URDF_DIR = REPO / "urdf"
#: the three real bent-tube builds the twin is calibrated on and compared with (fixtures/README.md)
REAL_RUNS_DIR = REPO / "fixtures" / "rpi_bent_tube"


def repo_path(p: str | Path) -> Path:
    """An absolute path: as given if absolute or existing, else relative to the repository."""
    path = Path(p)
    if path.is_absolute() or path.exists():
        return path.resolve()
    return REPO / path


def find_program(name: str, env_var: str, hint: str) -> Path:
    """A program of the build: $``env_var``, else the venv's bin/, else the build tree's, else PATH;
    FileNotFoundError with ``hint`` (how to get it) if none is executable."""
    env = os.environ.get(env_var)
    candidates = [Path(env)] if env else []
    candidates += [REPO / ".venv" / "bin" / name, REPO / "build" / name]
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    found = shutil.which(name)
    if found:
        return Path(found)
    raise FileNotFoundError(f"{name} not found: {hint} or set {env_var}")


def daemon_executable() -> Path:
    """arcloopd: $ARCLOOPD, else the venv's bin/arcloopd, else the build tree's, else PATH."""
    return find_program("arcloopd", "ARCLOOPD", "run `make setup`")
