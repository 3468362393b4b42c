"""A population whose updates run on Python threads of their own while the main thread steps the envs: the
measurement behind "pipelining does not reach the second core" (bench/gil_ceiling.py --pipelined; bench_population
item 5).

The engine (services/population_serial.py) acts, steps and updates on one thread. Here the main thread acts
(on a copy of the actors refreshed after every update, so it never reads weights mid-Adam-step) and steps the
envs; a learner thread samples, updates and writes priorities; all meet under one condition variable, and
each member's rate limiter still sets the pacing (`replay.samples_per_insert`): the env thread waits while a
member's refused chunk cannot go in, a learner while any of its members' tables cannot grant a batch. The acting
policy therefore lags the learner by up to the limiter's window, as a cluster's workers do.

`learner_groups` (sizes summing to S, in member order) splits the learning over several threads: each group
of members is updated by its own thread, as a population of its own (`common.population.stack_learners` of
its members), while one env thread still acts and steps all S. With the fused update (bench/fused_update.py)
each group's update is one GIL-free call, so two groups can run on the two cores at once: the one in-process
arrangement that keeps the acting and env stepping stacked over all S and still splits the update. The groups
then take their updates independently (like separate runs); `stop()` leaves each group's state in `groups`.

It stays in bench/: it changes the algorithm's timing (acting lag) and measured no faster (docs/architecture.md).
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from common.acting import explore_members
from common.config import RunConfig
from common.learner import Batch, LearnerState
from common.pacing import beta
from common.population import member, stack_batches, stack_learners, update_population
from common.replay.schema import LEARNER_KEYS
from services.population_serial import PopulationSerial


@dataclass
class LearnerGroup:
    """Members `lo`..`hi - 1`, updated by one thread as the population `state` (the whole population when the
    learning is not split)."""

    lo: int
    hi: int
    state: LearnerState
    updates: int = 0


class PipelinedPopulation(PopulationSerial):
    """`start()` launches the learner threads; `stop()` ends them (bounded joins) and re-raises what one raised."""

    def __init__(self, cfgs: list[RunConfig], run_dirs: list[Path], learner_groups: Sequence[int] | None = None
                 ) -> None:
        sizes = list(learner_groups) if learner_groups else [len(cfgs)]
        if min(sizes) < 1 or sum(sizes) != len(cfgs):
            raise ValueError(f"learner_groups {sizes}: positive sizes summing to the population's {len(cfgs)}")
        super().__init__(cfgs, run_dirs)
        self.group_sizes = sizes
        self.groups: list[LearnerGroup] = []
        self.cond = threading.Condition()
        self.acting_actor = copy.deepcopy(self.pop.actor).requires_grad_(False)
        self.threads: list[threading.Thread] = []  # the learner threads; empty: not pipelined now
        self.stopping = False
        self.error: BaseException | None = None

    @property
    def thread_updates(self) -> int:
        """Updates taken on the learner threads, in whole-population updates (each member's count, averaged)."""
        return sum(g.updates * (g.hi - g.lo) for g in self.groups) // self.size

    # --- the env thread -----------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        if not self.threads:
            return super().act(obs, active)
        s, n = self.size, self.spec.n_agents
        x = torch.from_numpy(np.ascontiguousarray(obs, np.float32)).reshape(s * n, 1, -1)
        with self.cond:
            logits = self.acting_actor(x).reshape(s, n, -1).numpy()
        warm = np.array([c.env_steps < self.cfg.explore.warmup_steps for c in self.counters])
        return explore_members(logits, self.spec, self.cfg.explore, self.explore_rngs, active, warm)

    def flush(self) -> None:
        if not self.threads:
            super().flush()
            return
        with self.cond:
            super().flush()
            self.cond.notify_all()
            while any(self.pending) and not self.stopping:  # back-pressure: the learner has to sample first
                self.cond.wait(1.0)
                self._insert_pending()

    def learn(self) -> int:
        return 0 if self.threads else super().learn()  # the learner threads do it

    # --- the learner threads ------------------------------------------------------------------------
    @torch.no_grad()
    def _refresh_group(self, g: LearnerGroup) -> None:
        """The acting copy takes group g's current actor weights into its members' seed slices (callers hold
        `cond`, or no learner thread runs)."""
        outer, seeds = self.acting_actor.seed_layout
        for dst, src in zip(self.acting_actor.parameters(), g.state.actor.parameters(), strict=True):
            dst.view(outer, seeds, -1)[:, g.lo:g.hi].copy_(src.view(outer, g.hi - g.lo, -1))

    def _refresh_acting(self) -> None:
        for g in self.groups:
            self._refresh_group(g)

    def _insert_pending(self) -> None:
        """What the limiters now admit of the refused chunks, in order (callers hold `cond`)."""
        for k, table in enumerate(self.tables):
            while self.pending[k] and table.can_insert(len(self.pending[k][0]["obs"])):
                table.insert(self.pending[k].pop(0))

    def _learner(self, g: LearnerGroup) -> None:
        b = self.cfg.algo.batch_size
        tables, rngs = self.tables[g.lo:g.hi], self.sample_rngs[g.lo:g.hi]
        try:
            while True:
                with self.cond:
                    while not self.stopping and not all(t.can_sample(b) for t in tables):
                        self.cond.wait(1.0)
                    if self.stopping:
                        return
                    bt = beta(self.cfg, g.state.updates)
                    samples = [t.sample(b, rng, beta=bt) for t, rng in zip(tables, rngs, strict=True)]
                batch = stack_batches([Batch.from_numpy({k: s.data[k] for k in LEARNER_KEYS}, s.weights)
                                       for s in samples])
                _, _, priorities = update_population(g.state, batch)  # outside the lock: the GIL-free part
                with self.cond:
                    if self.cfg.replay.kind != "uniform":
                        for t, s, p in zip(tables, samples, priorities, strict=True):
                            t.update_priorities(s.slots, s.generations, p)
                    self._refresh_group(g)
                    g.updates += 1
                    self._insert_pending()
                    self.cond.notify_all()
        except BaseException as exc:  # noqa: BLE001 - handed to stop(), which re-raises it in the caller
            with self.cond:
                self.error, self.stopping = exc, True
                self.cond.notify_all()

    def _make_groups(self) -> list[LearnerGroup]:
        """One group per size: the population itself when there is one, else each range of members stacked
        as a population of its own (copies of the members' networks, optimisers and generators)."""
        if len(self.group_sizes) == 1:
            return [LearnerGroup(0, self.size, self.pop)]
        groups, lo = [], 0
        for n in self.group_sizes:
            groups.append(LearnerGroup(lo, lo + n, stack_learners(self.cfg.algo,
                                                                  [member(self.pop, k) for k in range(lo, lo + n)])))
            lo += n
        return groups

    def start(self) -> None:
        """Start (or restart, keeping the groups' states and counts) the learner threads."""
        if self.threads:
            raise RuntimeError("the learner threads are already running")
        if not self.groups:
            self.groups = self._make_groups()
        self._refresh_acting()
        self.stopping, self.error = False, None
        self.threads = [threading.Thread(target=self._learner, args=(g,), name="population-learner", daemon=True)
                        for g in self.groups]
        for t in self.threads:
            t.start()

    def stop(self, timeout: float = 60.0) -> None:
        if not self.threads:
            return
        with self.cond:
            self.stopping = True
            self.cond.notify_all()
        for t in self.threads:
            t.join(timeout)
        alive = [j for j, t in enumerate(self.threads) if t.is_alive()]
        self.threads = []
        if self.error is not None:
            raise RuntimeError("a learner thread of the population failed") from self.error
        if alive:
            raise RuntimeError(f"learner threads {alive} (groups {self.group_sizes}) did not stop within {timeout} s")
