"""Item selectors for a replay `Table`: uniform, proportional prioritised, cluster-stratified."""

from __future__ import annotations

from common.replay.samplers.clustered import ClusteredSampler
from common.replay.samplers.prioritized import PrioritizedSampler
from common.replay.samplers.uniform import UniformSampler

__all__ = ["ClusteredSampler", "PrioritizedSampler", "UniformSampler"]
