"""The episode's random draw: radar layout, ranges, frequencies, scan phases and the swarm's start.

Kept apart from the env so the draw is one function of (config, rng) and tests can build scenes by hand.
The nominal layout is jittered a little; the draw is repeated (bounded) until the pilot's path is blocked at
reset, so every episode starts with a task to do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.envs.maccsp.config import MaccspConfig
from common.envs.maccsp.models import band_index


@dataclass
class Scene:
    """Per-episode constants (arrays over radars) and the swarm's initial state (arrays over UAVs)."""

    radar_xy: np.ndarray  # (m, 2) km
    radar_range: np.ndarray  # (m,) km, maximum detection distance D_blue
    radar_freq: np.ndarray  # (m,) GHz
    radar_band: np.ndarray  # (m,) int, 0 low / 1 medium / 2 high
    radar_fast: np.ndarray  # (m,) bool
    radar_period: np.ndarray  # (m,) s
    radar_phase: np.ndarray  # (m,) s, scan-cycle offset at t = 0
    uav_xy: np.ndarray  # (n, 2) km
    uav_heading: np.ndarray  # (n,) rad, 0 = +x (towards blue)


def draw_frequencies(cfg: MaccspConfig, rng: np.random.Generator) -> np.ndarray:
    """A random band per radar, then a log-uniform frequency inside it [GHz]."""
    edges = np.log(np.asarray(cfg.band_edges_ghz))
    band = rng.integers(0, 3, cfg.n_radars)
    lo, hi = edges[band], edges[band + 1]
    # keep 1% away from the band edges so the band of a drawn frequency is never a rounding question
    u = rng.uniform(0.01, 0.99, cfg.n_radars)
    return np.exp(lo + u * (hi - lo))


def draw_scene(cfg: MaccspConfig, rng: np.random.Generator) -> Scene:
    """One draw of the scene (no blocked-path check; see `MaccspEnv.reset`)."""
    m, n = cfg.n_radars, cfg.n_uavs
    jitter = cfg.layout_jitter_km
    hw, hh = cfg.half_extent
    radar_xy = np.asarray(cfg.radar_xy_km, np.float64) + rng.uniform(-jitter, jitter, (m, 2))
    radar_xy = np.clip(radar_xy, [-hw, -hh], [hw, hh])
    rj = cfg.range_jitter_frac
    radar_range = np.asarray(cfg.radar_range_km, np.float64) * rng.uniform(1 - rj, 1 + rj, m)
    freq = draw_frequencies(cfg, rng) if cfg.randomize_frequencies else np.asarray(cfg.radar_freq_ghz, float)
    period = np.asarray(cfg.radar_period_s, np.float64)
    phase = rng.uniform(0.0, 1.0, m) * period
    ys = (np.arange(n) - 0.5 * (n - 1)) * cfg.uav_start_spacing_km
    uj = cfg.uav_start_jitter_km
    uav_xy = np.stack([np.full(n, cfg.uav_start_x_km), ys], axis=1) + rng.uniform(-uj, uj, (n, 2))
    uav_xy = np.clip(uav_xy, [-hw, -hh], [hw, hh])
    return Scene(
        radar_xy=radar_xy,
        radar_range=radar_range,
        radar_freq=freq,
        radar_band=band_index(freq, cfg.band_edges_ghz),
        radar_fast=np.asarray(cfg.radar_fast_scan, bool),
        radar_period=period,
        radar_phase=phase,
        uav_xy=uav_xy,
        uav_heading=np.zeros(n),
    )
