"""Replay for joint multi-agent transitions, in Reverb's vocabulary: storage, sampler, remover, rate limiter.

Samplers: uniform, proportional PER (sum tree) and ECL-MAD3PG's cluster-stratified sampler (paper Sec. 3.2;
the algorithm is written out in `samplers/clustered.py`). Use `make_table(cfg, spec)`; see `table.py`.
"""

from __future__ import annotations

from common.replay.batch import SampleBatch
from common.replay.factory import make_table
from common.replay.rate_limiter import MinSize, RateLimiterError, SampleToInsertRatio
from common.replay.table import Table

__all__ = ["MinSize", "RateLimiterError", "SampleBatch", "SampleToInsertRatio", "Table", "make_table"]
