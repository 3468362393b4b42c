"""Per-worker bookkeeping of experience sequence numbers: de-duplication, acks and gap counting.

A worker numbers its batches 0, 1, 2, ...; the buffer stores a (worker, seq) once, acknowledges it, and
re-acknowledges a resent duplicate without storing it again. `upto` is the highest seq below which every
seq has been stored; stored seqs above it are kept in a small set until the hole closes. A hole that a
later seq jumps over is a batch lost in transit (a crash window); `gaps` counts those missing seqs.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class WorkerLedger:
    upto: int = -1
    above: set[int] = field(default_factory=set)
    duplicates: int = 0
    stored: int = 0

    def seen(self, seq: int) -> bool:
        return seq <= self.upto or seq in self.above

    def mark(self, seq: int) -> None:
        self.stored += 1
        self.above.add(seq)
        while self.upto + 1 in self.above:
            self.upto += 1
            self.above.discard(self.upto)

    @property
    def gaps(self) -> int:
        """Seqs below the highest stored one that never arrived."""
        if not self.above:
            return 0
        return max(self.above) - self.upto - len(self.above)

    def ack_seqs(self, limit: int) -> tuple[int, ...]:
        return tuple(sorted(self.above)[-limit:])
