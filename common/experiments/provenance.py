"""Where results came from: the git commit of the working tree (and whether it had uncommitted changes).

Used by the suite runner (recorded in each run's DONE marker) and by the report (printed with the tables).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from common.experiments.suite import REPO_ROOT


def _git(*args: str, cwd: Path = REPO_ROOT) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_commit() -> dict[str, str | bool | None]:
    """{"commit": HEAD or None, "dirty": tracked files differ from HEAD}."""
    head = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": head, "dirty": bool(status) if status is not None else None}


def describe(info: dict) -> str:
    if not info.get("commit"):
        return "unknown (not a git checkout)"
    return f"{info['commit']}" + (" + uncommitted changes" if info.get("dirty") else "")
