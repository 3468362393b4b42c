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


def _prune(root: Path, keep: int) -> None:
    done = sorted((p for p in root.iterdir() if p.is_dir() and p.name.startswith("step_")),
                  key=lambda p: int(p.name.split("_")[1]))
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
