"""A population whose updates run on a second Python thread while the first steps the envs: the measurement
behind "pipelining does not reach the second core" (bench/gil_ceiling.py --pipelined; bench_population item 5).

The engine (services/population_serial.py) acts, steps and updates on one thread. Here the main thread acts
(on a copy of the actors refreshed after every update, so it never reads weights mid-Adam-step) and steps the
envs; a learner thread samples, updates and writes priorities; both meet under one condition variable, and
each member's rate limiter still sets the pacing (`replay.samples_per_insert`): the env thread waits while a
member's refused chunk cannot go in, the learner while any member's table cannot grant a batch. The acting
policy therefore lags the learner by up to the limiter's window, as a cluster's workers do.

It stays in bench/: it changes the algorithm's timing (acting lag) and measured no faster (docs/architecture.md).
"""

from __future__ import annotations

import copy
import threading
from pathlib import Path

import numpy as np
import torch

from common.acting import explore_members
from common.config import RunConfig
from common.learner import Batch
from common.pacing import beta
from common.population import stack_batches, update_population
from common.replay.schema import LEARNER_KEYS
from services.population_serial import PopulationSerial


class PipelinedPopulation(PopulationSerial):
    """`start()` launches the learner thread; `stop()` ends it (bounded join) and re-raises what it raised."""

    def __init__(self, cfgs: list[RunConfig], run_dirs: list[Path]) -> None:
        super().__init__(cfgs, run_dirs)
        self.cond = threading.Condition()
        self.acting_actor = copy.deepcopy(self.pop.actor).requires_grad_(False)
        self.thread: threading.Thread | None = None
        self.stopping = False
        self.error: BaseException | None = None
        self.thread_updates = 0

    # --- the env thread -----------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        if self.thread is None:
            return super().act(obs, active)
        s, n = self.size, self.spec.n_agents
        x = torch.from_numpy(np.ascontiguousarray(obs, np.float32)).reshape(s * n, 1, -1)
        with self.cond:
            logits = self.acting_actor(x).reshape(s, n, -1).numpy()
        warm = np.array([c.env_steps < self.cfg.explore.warmup_steps for c in self.counters])
        return explore_members(logits, self.spec, self.cfg.explore, self.explore_rngs, active, warm)

    def flush(self) -> None:
        if self.thread is None:
            super().flush()
            return
        with self.cond:
            super().flush()
            self.cond.notify_all()
            while any(self.pending) and not self.stopping:  # back-pressure: the learner has to sample first
                self.cond.wait(1.0)
                self._insert_pending()

    def learn(self) -> int:
        return super().learn() if self.thread is None else 0  # the learner thread does it

    # --- the learner thread -------------------------------------------------------------------------
    @torch.no_grad()
    def _refresh_acting(self) -> None:
        """The acting copy takes the learner's current actor weights (callers hold `cond`, or no thread runs)."""
        for dst, src in zip(self.acting_actor.parameters(), self.pop.actor.parameters(), strict=True):
            dst.copy_(src)

    def _insert_pending(self) -> None:
        """What the limiters now admit of the refused chunks, in order (callers hold `cond`)."""
        for k, table in enumerate(self.tables):
            while self.pending[k] and table.can_insert(len(self.pending[k][0]["obs"])):
                table.insert(self.pending[k].pop(0))

    def _learner(self) -> None:
        b = self.cfg.algo.batch_size
        try:
            while True:
                with self.cond:
                    while not self.stopping and not all(t.can_sample(b) for t in self.tables):
                        self.cond.wait(1.0)
                    if self.stopping:
                        return
                    bt = beta(self.cfg, self.pop.updates)
                    samples = [t.sample(b, rng, beta=bt) for t, rng in zip(self.tables, self.sample_rngs, strict=True)]
                batch = stack_batches([Batch.from_numpy({k: s.data[k] for k in LEARNER_KEYS}, s.weights)
                                       for s in samples])
                _, _, priorities = update_population(self.pop, batch)  # outside the lock: the GIL-free part
                with self.cond:
                    if self.cfg.replay.kind != "uniform":
                        for t, s, p in zip(self.tables, samples, priorities, strict=True):
                            t.update_priorities(s.slots, s.generations, p)
                    self._refresh_acting()
                    self.thread_updates += 1
                    self._insert_pending()
                    self.cond.notify_all()
        except BaseException as exc:  # noqa: BLE001 - handed to stop(), which re-raises it in the caller
            with self.cond:
                self.error, self.stopping = exc, True
                self.cond.notify_all()

    def start(self) -> None:
        if self.thread is not None:
            raise RuntimeError("the learner thread is already running")
        self._refresh_acting()
        self.stopping = False
        self.thread = threading.Thread(target=self._learner, name="population-learner", daemon=True)
        self.thread.start()

    def stop(self, timeout: float = 60.0) -> None:
        if self.thread is None:
            return
        with self.cond:
            self.stopping = True
            self.cond.notify_all()
        self.thread.join(timeout)
        alive, self.thread = self.thread.is_alive(), None
        if self.error is not None:
            raise RuntimeError("the population's learner thread failed") from self.error
        if alive:
            raise RuntimeError(f"the population's learner thread did not stop within {timeout} s")
