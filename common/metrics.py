"""JSON-lines metrics: one record per line, each with a `kind` (episode, train, eval) and the env `step`.

Names follow fixed prefixes (`losses/`, `q/`, `learner/`) so plots and reports can find them by name.
Records are flushed per line, so a crashed run keeps everything written before the crash.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def _clean(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null rather than producing an unreadable file."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):
        return _clean(value.item())
    return value


class MetricsWriter:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "a", buffering=1)  # noqa: SIM115 - held open for the run

    def write(self, kind: str, step: int, **fields: Any) -> None:
        self._file.write(json.dumps(_clean({"kind": kind, "step": int(step), **fields})) + "\n")

    def close(self) -> None:
        self._file.close()


def read_metrics(path: Path, kind: str | None = None) -> list[dict[str, Any]]:
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    return [r for r in rows if kind is None or r["kind"] == kind]
