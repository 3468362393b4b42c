"""Atomic checkpoints in weights-only formats: torch tensors (.pt loaded with weights_only=True), numpy
arrays (.npz, allow_pickle=False) and JSON. Nothing here can execute code when read back.

Layout: <run>/checkpoints/step_<N>/{learner.pt, replay.npz, trainer.json} written into a temporary sibling
directory, fsynced, then renamed into place; <run>/checkpoints/LATEST names the newest one and is replaced
atomically last, so a crash at any point leaves the previous checkpoint intact and LATEST pointing at it.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

LATEST = "LATEST"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_checkpoint(root: Path, name: str, tensors: dict[str, Any], arrays: dict[str, np.ndarray],
                    meta: dict[str, Any], keep: int = 2) -> Path:
    """Write one checkpoint directory atomically and point LATEST at it; keep the newest `keep`."""
    root.mkdir(parents=True, exist_ok=True)
    final = root / name
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{name}."))
    try:
        torch.save(tensors, tmp / "learner.pt")
        with open(tmp / "replay.npz", "wb") as f:
            np.savez(f, **arrays)
        (tmp / "trainer.json").write_text(json.dumps(meta, indent=1))
        for p in tmp.iterdir():
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
        _fsync_dir(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    write_text_atomic(root / LATEST, name)
    _prune(root, keep)
    return final


def _order(name: str) -> tuple[int, int]:
    """Sort key of a checkpoint name: step_<env steps> or a population's step_<env steps>_r<round>."""
    parts = name.split("_")
    rnd = int(parts[2][1:]) if len(parts) > 2 and parts[2][:1] == "r" and parts[2][1:].isdigit() else 0
    return int(parts[1]), rnd


def _prune(root: Path, keep: int) -> None:
    done = sorted((p for p in root.iterdir() if p.is_dir() and p.name.startswith("step_")),
                  key=lambda p: _order(p.name))
    for old in done[:-keep]:
        shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(root: Path) -> Path | None:
    pointer = root / LATEST
    if not pointer.exists():
        return None
    path = root / pointer.read_text().strip()
    return path if path.is_dir() else None


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint directory back: (tensors, arrays, meta), weights-only throughout."""
    tensors = torch.load(path / "learner.pt", weights_only=True, map_location="cpu")
    with np.load(path / "replay.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads((path / "trainer.json").read_text())
    return tensors, arrays, meta


POPULATION_ENGINE = "population"
"""`engine` in the trainer.json of a population member's checkpoint (serial mode's checkpoints have none)."""


def _meta(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads((path / "trainer.json").read_text())
    except (OSError, ValueError):
        return None


def is_population_checkpoint(run_dir: Path) -> bool:
    """Whether the run's latest checkpoint was written by a population (so it resumes as one)."""
    latest = latest_checkpoint(Path(run_dir) / "checkpoints")
    meta = _meta(latest) if latest is not None else None
    return meta is not None and meta.get("engine") == POPULATION_ENGINE


def population_rounds(run_dir: Path) -> dict[int, Path]:
    """Population round -> that round's checkpoint directory, for every population checkpoint of a run."""
    root, found = Path(run_dir) / "checkpoints", {}
    for p in sorted(root.glob("step_*")) if root.is_dir() else []:
        meta = _meta(p)
        if meta is not None and meta.get("engine") == POPULATION_ENGINE:
            found[int(meta["round"])] = p
    return found


def resume_points(run_dirs: list[Path]) -> list[Path]:
    """Each member's checkpoint of the newest population round every member holds (a crash between two
    members' writes leaves the newest round incomplete; the one before is still kept by every member)."""
    rounds = [population_rounds(d) for d in run_dirs]
    common = set.intersection(*(set(r) for r in rounds)) if rounds else set()
    for best in sorted(common, reverse=True):
        points = [r[best] for r in rounds]
        if len({json.dumps((_meta(p) or {}).get("members")) for p in points}) == 1:  # one population's round
            return points
    raise ValueError(f"no population checkpoint round held by every member of {[str(d) for d in run_dirs]} "
                     "(from one population)")


def population_members(run_dir: Path) -> tuple[str, ...] | None:
    """The members (run directories) of the population that wrote the run's newest population checkpoint."""
    rounds = population_rounds(run_dir)
    meta = _meta(rounds[max(rounds)]) if rounds else None
    return tuple(meta["members"]) if meta and "members" in meta else None
