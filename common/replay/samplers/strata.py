"""Dense per-stratum membership: which live slots are in which stratum, with O(1) uniform draws inside one.

`members[c, :cnt[c]]` lists stratum c's slots, `pos[s]` is slot s's position in its row and `label[s]` its
stratum (-1: not live). Drawing uniformly from stratum c is `members[c, randint(cnt[c])]`. Moving a batch of
slots is vectorised per source stratum (a loop over at most K strata, never over slots): the moving entries
that sit below the row's new length leave holes, the staying entries at or above the new length fill them.
"""

from __future__ import annotations

import numpy as np

from common.replay.samplers.base import load_array


class DenseStrata:
    """Membership of up to `capacity` slots in `k` strata, as dense int32 arrays."""

    def __init__(self, k: int, capacity: int) -> None:
        self.k = int(k)
        self.members = np.zeros((self.k, capacity), dtype=np.int32)
        self.cnt = np.zeros(self.k, dtype=np.int64)
        self.pos = np.zeros(capacity, dtype=np.int32)
        self.label = np.full(capacity, -1, dtype=np.int16)

    def rebuild(self, slots: np.ndarray, labels: np.ndarray) -> None:
        """Replace all membership: `slots[i]` (distinct, ascending) joins stratum `labels[i]`; others go."""
        slots = np.asarray(slots, dtype=np.int64)
        labels = np.asarray(labels, dtype=np.int16)
        order = np.argsort(labels.astype(np.uint8) if self.k <= 256 else labels, kind="stable")  # radix sort
        ordered = slots[order]
        self.cnt[:] = np.bincount(labels, minlength=self.k)
        starts = np.concatenate(([0], np.cumsum(self.cnt)[:-1]))
        self.pos[ordered] = np.arange(len(ordered)) - np.repeat(starts, self.cnt)
        for c in range(self.k):
            self.members[c, : self.cnt[c]] = ordered[starts[c] : starts[c] + self.cnt[c]]
        if slots.size and slots[0] == 0 and slots[-1] == slots.size - 1:  # sorted prefix [0, n): FIFO's case
            self.label[: slots.size] = labels
            self.label[slots.size :] = -1
        else:
            self.label[:] = -1
            self.label[slots] = labels

    def move(self, slots: np.ndarray, dest: int) -> None:
        """Move distinct `slots` (live or not) to the end of stratum `dest`."""
        slots = np.asarray(slots, dtype=np.int64)
        src = self.label[slots]
        for c in np.unique(src[src >= 0]):
            self._remove(int(c), slots[src == c])
        start = self.cnt[dest]
        self.members[dest, start : start + len(slots)] = slots
        self.pos[slots] = np.arange(start, start + len(slots))
        self.cnt[dest] += len(slots)
        self.label[slots] = dest

    def _remove(self, c: int, leaving: np.ndarray) -> None:
        old, new = int(self.cnt[c]), int(self.cnt[c]) - len(leaving)
        at = self.pos[leaving].astype(np.int64)
        holes = at[at < new]
        staying_tail = np.ones(old - new, dtype=bool)
        staying_tail[at[at >= new] - new] = False
        tail = self.members[c, new + np.flatnonzero(staying_tail)]
        self.members[c, holes] = tail
        self.pos[tail] = holes
        self.cnt[c] = new
        self.label[leaving] = -1

    def live(self) -> np.ndarray:
        """All live slots (stratum by stratum)."""
        return np.concatenate([self.members[c, : self.cnt[c]] for c in range(self.k)]).astype(np.int64)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "sampler/members": self.members.copy(),
            "sampler/cnt": self.cnt.copy(),
            "sampler/pos": self.pos.copy(),
            "sampler/label": self.label.copy(),
        }

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        for name in ("members", "cnt", "pos", "label"):
            arr = getattr(self, name)
            arr[...] = load_array(d, f"sampler/{name}", arr)
        self.check()

    def check(self) -> None:
        """Raise ValueError unless members, pos, label and cnt describe the same membership."""
        live = self.live()
        labels = np.repeat(np.arange(self.k), self.cnt)
        positions = np.concatenate([np.arange(n) for n in self.cnt]) if live.size else live
        if (
            np.count_nonzero(self.label >= 0) != live.size
            or not np.array_equal(self.label[live], labels)
            or not np.array_equal(self.pos[live], positions)
        ):
            raise ValueError("stratum membership arrays are inconsistent")
