"""Per-worker bookkeeping of experience sequence numbers: de-duplication, acks, crash-window losses.

A worker numbers its batches 0, 1, 2, ... and keeps on numbering across its own restarts (see
services/rollout/service.py). For every worker the buffer keeps one `WorkerLedger` of the seqs it has
*accounted for*: stored in the table, or written off as lost. `upto` is the highest seq at and below which
every seq is accounted for; accounted seqs above it wait in `above` until the hole closes.

- A resent batch whose seq is already accounted for is a duplicate: counted, re-acknowledged, never stored.
- When a restarted worker asks where to continue (`write_off`), every seq up to the last one its previous
  incarnation sent that the buffer never received (and does not hold in its queue) is written off: those
  batches were lost in the crash window, and `lost` counts them exactly. A written-off batch that still
  arrives afterwards (it was in flight) is stored after all and moves from `lost` to `late`.
- `gaps` counts the holes still open below the highest accounted seq: batches in transit or being resent;
  they close by themselves while the worker lives.
The whole ledger round-trips through numpy arrays (`ledgers_state` / `ledgers_from_state`), so the buffer's
snapshots can hold it with `np.savez` and no pickle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_WRITE_OFF = 100_000
"""A restart may write off at most this many seqs at once (a claim beyond it is refused as implausible)."""
KEEP_WRITTEN_OFF = 4096
"""Written-off seqs remembered for late arrivals; older ones count as lost for good."""
SCALARS = ("upto", "stored", "rows", "duplicates", "lost", "late", "restarts")


@dataclass
class WorkerLedger:
    upto: int = -1
    above: set[int] = field(default_factory=set)
    stored: int = 0
    """Distinct batches stored in the table."""
    rows: int = 0
    """Transitions stored in the table."""
    duplicates: int = 0
    lost: int = 0
    late: int = 0
    restarts: int = 0
    """Resumes of an incarnation that followed an earlier one (the buffer counts them; see on_resume)."""
    written_off: set[int] = field(default_factory=set)

    def seen(self, seq: int) -> bool:
        """True when `seq` is accounted for (a resend of it is a duplicate)."""
        return (seq <= self.upto or seq in self.above) and seq not in self.written_off

    def mark(self, seq: int, rows: int) -> None:
        """`seq` (with `rows` transitions) was stored."""
        self.stored += 1
        self.rows += int(rows)
        if seq in self.written_off:
            self.written_off.discard(seq)
            self.lost -= 1
            self.late += 1
            return
        self._account(seq)

    def _account(self, seq: int) -> None:
        self.above.add(seq)
        while self.upto + 1 in self.above:
            self.upto += 1
            self.above.discard(self.upto)

    @property
    def highest(self) -> int:
        """The highest seq accounted for (-1: none)."""
        return max(self.above) if self.above else self.upto

    @property
    def gaps(self) -> int:
        """Seqs below the highest accounted one that are not accounted for (in transit or being resent)."""
        if not self.above:
            return 0
        return max(self.above) - self.upto - len(self.above)

    def write_off(self, top: int, keep: set[int]) -> int:
        """A worker restarted after sending seqs up to `top`: write off every seq <= top that is neither
        accounted for nor in `keep` (batches queued in the buffer). Returns how many were written off."""
        if top - self.upto > MAX_WRITE_OFF:
            raise ValueError(f"exp_ack.sent: {top} is {top - self.upto} seqs past the last accounted one "
                             f"({self.upto}); more than {MAX_WRITE_OFF} lost batches is not a crash window")
        lost = [s for s in range(self.upto + 1, top + 1) if s not in self.above and s not in keep]
        for s in lost:
            self._account(s)
            self.written_off.add(s)
        if len(self.written_off) > KEEP_WRITTEN_OFF:
            self.written_off = set(sorted(self.written_off)[-KEEP_WRITTEN_OFF:])
        self.lost += len(lost)
        return len(lost)

    def ack(self, limit: int = 512) -> tuple[int, tuple[int, ...]]:
        """(upto, the highest `limit` accounted seqs above it): what an ExperienceAck carries."""
        return self.upto, tuple(sorted(self.above)[-limit:])

    def copy(self) -> WorkerLedger:
        return WorkerLedger(**{k: getattr(self, k) for k in SCALARS}, above=set(self.above),
                            written_off=set(self.written_off))


def _ragged(sets: list[set[int]]) -> tuple[np.ndarray, np.ndarray]:
    lengths = np.asarray([len(s) for s in sets], np.int64)
    flat = [x for s in sets for x in sorted(s)]
    return np.asarray(flat, np.int64), lengths


def ledgers_state(ledgers: dict[str, WorkerLedger]) -> dict[str, np.ndarray]:
    """Every worker's ledger as numpy arrays (names as a unicode array, sets as flat arrays + lengths)."""
    names = sorted(ledgers)
    above, above_len = _ragged([ledgers[n].above for n in names])
    off, off_len = _ragged([ledgers[n].written_off for n in names])
    scalars = np.asarray([[getattr(ledgers[n], k) for k in SCALARS] for n in names], np.int64).reshape(-1,
                                                                                                       len(SCALARS))
    return {"ledger/workers": np.asarray(names, dtype=np.str_) if names else np.zeros(0, "<U1"),
            "ledger/scalars": scalars, "ledger/above": above, "ledger/above_len": above_len,
            "ledger/written_off": off, "ledger/written_off_len": off_len}


def ledgers_from_state(d: dict[str, np.ndarray]) -> dict[str, WorkerLedger]:
    """The inverse of `ledgers_state`; ValueError when the arrays do not describe a ledger."""
    names = [str(n) for n in np.asarray(d["ledger/workers"]).reshape(-1)]
    scalars = np.asarray(d["ledger/scalars"], np.int64).reshape(-1, len(SCALARS))
    if len(scalars) != len(names):
        raise ValueError(f"ledger: {len(names)} workers but {len(scalars)} scalar rows")
    out: dict[str, WorkerLedger] = {}
    splits = {}
    for key in ("above", "written_off"):
        flat, lengths = np.asarray(d[f"ledger/{key}"], np.int64), np.asarray(d[f"ledger/{key}_len"], np.int64)
        if len(lengths) != len(names) or lengths.sum() != len(flat) or (lengths < 0).any():
            raise ValueError(f"ledger/{key}: lengths do not match the workers or the values")
        splits[key] = np.split(flat, np.cumsum(lengths)[:-1]) if names else []
    for i, name in enumerate(names):
        values = {k: int(v) for k, v in zip(SCALARS, scalars[i], strict=True)}
        out[name] = WorkerLedger(**values, above={int(x) for x in splits["above"][i]},
                                 written_off={int(x) for x in splits["written_off"][i]})
    return out
