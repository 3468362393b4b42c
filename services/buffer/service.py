"""The buffer service: the run's replay table (uniform / PER / cluster-stratified) behind Zenoh.

    ecl buffer --config FILE          (or python -m services.buffer --config FILE)

- subscribes to every worker's experience; each batch is validated against the env spec, de-duplicated by
  (worker, seq), queued, inserted when the rate limiter allows, then acknowledged (workers resend what stays
  unacknowledged, so a full table slows the workers down instead of losing data);
- answers sample queries (`batch_size`, `count`, `beta`) with transitions, slots, generations, probabilities
  and IS weights, or an error reply saying why it cannot sample yet;
- applies the learner's priority updates (stale generations are ignored by the table).
The table is not thread-safe and Zenoh callbacks run on their own threads, so one lock guards it.
"""

from __future__ import annotations

import logging
import threading
from collections import deque

import numpy as np
import zenoh

from common.config import RunConfig
from common.envs import make_env
from common.replay import Table, make_table
from common.rerun_log import log_scalars, open_recording
from common.wire import (
    ExperienceAck,
    ExperienceBatch,
    SampledBatch,
    SampleReply,
    Transitions,
    decode_experience,
    decode_priorities,
    decode_sample_request,
    encode_ack,
    encode_sample_reply,
)
from services.host import ServiceHost
from services.ledger import WorkerLedger

log = logging.getLogger("ecl")
FIELDS = ("obs", "act", "rew", "next_obs", "terminated", "truncated")


def check_pacing(table: Table, cfg: RunConfig) -> None:
    """Refuse at start-up a pacing that could never grant a worker's insert or the learner's sample
    (RateLimiterError says why); Reverb's SampleToInsertRatio refuses such settings the same way."""
    table.rate_limiter.check_request(cfg.cluster.exp_batch, inserting=True)
    table.rate_limiter.check_request(cfg.algo.batch_size, inserting=False)


def validate_pacing(cfg: RunConfig) -> None:
    """The same check without building a full-size table (for `ecl up`)."""
    from common.replay.factory import make_rate_limiter

    limiter = make_rate_limiter(cfg.replay)
    limiter.check_request(cfg.cluster.exp_batch, inserting=True)
    limiter.check_request(cfg.algo.batch_size, inserting=False)


class Buffer:
    def __init__(self, host: ServiceHost, cfg: RunConfig) -> None:
        env = make_env(cfg.env)
        self.spec = env.spec
        env.close()
        self.host, self.cfg = host, cfg
        self.table = make_table(cfg.replay, self.spec)
        check_pacing(self.table, cfg)
        self.rng = np.random.default_rng(cfg.seed + 11)
        self.lock = threading.Lock()
        self.pending: deque[ExperienceBatch] = deque()
        self.ledgers: dict[str, WorkerLedger] = {}
        self.priority_updates = 0
        self.priority_rows_applied = 0

    # --- experience ---------------------------------------------------------------------------------
    def on_experience(self, sample: zenoh.Sample) -> None:
        batch = decode_experience(sample.payload.to_bytes(), self.spec)
        worker = self.host.keys.worker_of(str(sample.key_expr))
        if worker != batch.worker_id:
            raise ValueError(f"exp.worker_id {batch.worker_id!r} published on {worker!r}'s key")
        with self.lock:
            ledger = self.ledgers.setdefault(worker, WorkerLedger())
            if ledger.seen(batch.seq) or any(p.worker_id == worker and p.seq == batch.seq for p in self.pending):
                ledger.duplicates += 1
                self._ack(worker)
                return
            self.pending.append(batch)
            self._drain()

    def _drain(self) -> None:
        while self.pending and self.table.can_insert(self.pending[0].data.batch_size):
            batch = self.pending.popleft()
            self.table.insert({k: np.asarray(getattr(batch.data, k)) for k in FIELDS})
            self.ledgers[batch.worker_id].mark(batch.seq)
            self._ack(batch.worker_id)

    def _ack(self, worker: str) -> None:
        ledger = self.ledgers[worker]
        ack = ExperienceAck(worker_id=worker, upto=ledger.upto, seqs=ledger.ack_seqs(512))
        self.host.session.put(self.host.keys.exp_ack(worker), encode_ack(ack))
        self.host.count("messages_out")

    # --- sampling -----------------------------------------------------------------------------------
    def on_sample(self, query: zenoh.Query) -> None:
        req = decode_sample_request(query.parameters)
        with self.lock:
            rows = req.batch_size * req.count
            if not self.table.can_sample(rows):
                raise ValueError(f"cannot sample {rows} rows yet: table size {self.table.size}, "
                                 f"{self.table.rate_limiter.describe()}")
            batches = []
            for _ in range(req.count):
                s = self.table.sample(req.batch_size, self.rng, beta=req.beta)
                data = Transitions(**{k: s.data[k] for k in FIELDS})
                batches.append(SampledBatch(data, s.slots, s.generations, s.probabilities, s.weights))
            size = self.table.size
            self._drain()
        query.reply(query.key_expr, encode_sample_reply(SampleReply(table_size=size, batches=tuple(batches))))
        self.host.count("messages_out")

    def on_priorities(self, sample: zenoh.Sample) -> None:
        upd = decode_priorities(sample.payload.to_bytes())
        with self.lock:
            self.priority_rows_applied += self.table.update_priorities(upd.slots, upd.generations, upd.priorities)
            self.priority_updates += 1

    # --- status -------------------------------------------------------------------------------------
    def status(self) -> dict:
        with self.lock:
            return {
                "buffer_size": self.table.size, "inserts_total": self.table.inserts_total,
                "samples_total": self.table.samples_total, "pending_batches": len(self.pending),
                "priority_updates": self.priority_updates, "priority_rows_applied": self.priority_rows_applied,
                "workers_seen": len(self.ledgers),
                "duplicates": sum(x.duplicates for x in self.ledgers.values()),
                "sequence_gaps": sum(x.gaps for x in self.ledgers.values()),
                "sampler": self.cfg.replay.kind,
            }


def main(cfg: RunConfig, instance: str = "0") -> int:
    with ServiceHost("buffer", instance, cfg) as host:
        buf = Buffer(host, cfg)
        host.declare_subscriber(host.keys.exp_all, buf.on_experience)
        host.declare_subscriber(host.keys.buffer_priorities, buf.on_priorities)
        host.declare_queryable(host.keys.buffer_sample, buf.on_sample)
        host.status_provider = buf.status
        rec = open_recording(host.run_dir / "buffer.rrd", cfg.run_id)
        tick = 0
        while not host.wait(cfg.cluster.status_every_s):
            with buf.lock:
                buf._drain()
            status = buf.status()
            tick += 1
            values = {f"buffer/{k}": status[k] for k in ("buffer_size", "inserts_total", "samples_total")}
            log_scalars(rec, tick, values, timeline="tick")
        rec.flush()
    return 0
