"""The seven reward terms of Sec. 4.2.5 (Eq. 31-37), one (n_uavs,) array each; Eq. 38 is their sum.

Every term is per UAV. `reward_terms` returns them as columns of an (n_uavs, 7) array so the env can
report each term in `infos[agent]["reward_terms"]` and the tests can check that each one fires.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from common.envs.maccsp.config import MaccspConfig
from common.envs.maccsp.sim import SimState, StepEvents

TERM_NAMES = ("R1_comm", "R2_approach", "R3_detected", "R4_located", "R5_jamming", "R6_blocked", "R7_path")


@lru_cache(maxsize=8)
def _diag_inf(n: int) -> np.ndarray:
    out = np.zeros((n, n))
    np.fill_diagonal(out, np.inf)
    out.setflags(write=False)
    return out


def r1_comm(pair_dist: np.ndarray, alive: np.ndarray, all_alive: bool, comm_km: float, scale: float
            ) -> np.ndarray:
    """Eq. 31: 100 (C/D - 1) if D > C else 0, with D the distance to the nearest live teammate.

    pair_dist: (n, n) distances between UAVs. A UAV with no live teammate gets 0 (nobody to keep in range).
    """
    n = pair_dist.shape[0]
    if n < 2:
        return np.zeros(n)
    d = pair_dist + _diag_inf(n)
    if not all_alive:
        d[:, ~alive] = np.inf
    nearest = d.min(axis=1)
    if not all_alive:
        nearest[np.isinf(nearest)] = 0.0
    # C/D - 1 < 0 exactly when D > C, so the branch of Eq. 31 is a min with 0
    return scale * np.minimum(comm_km / np.maximum(nearest, 1e-9) - 1.0, 0.0)


def r2_approach(d_now: np.ndarray, d_start: np.ndarray, zone_km: float, margin_km: float,
                far: float, near: float) -> np.ndarray:
    """Eq. 32 (denominator read as the start distance to the zone edge, d_start - D_blue).

    Outside the zone (d_now > D_blue - 2): 500 (D_blue - d_now) / (d_start - D_blue), i.e. -500 at the
    start rising to ~0 at the zone edge; inside: 100 (1 - d_now / D_blue), up to +100 on the target.
    """
    coef = far / np.maximum(d_start - zone_km, 1.0)
    return np.where(d_now > zone_km - margin_km, coef * (zone_km - d_now), near - (near / zone_km) * d_now)


def reward_terms(cfg: MaccspConfig, s: SimState, ev: StepEvents, pair_dist: np.ndarray, d_target: np.ndarray,
                 path_opened: bool) -> np.ndarray:
    """(n, 7) float64: R1..R7 for every UAV after step events `ev`; zero rows for UAVs already down.

    pair_dist (n, n) and d_target (n,) are distances [km] between UAVs and from each UAV to the target.
    """
    out = np.empty((d_target.shape[0], 7))
    out[:, 0] = r1_comm(pair_dist, ev.live, ev.all_live, cfg.comm_range_km, cfg.r1_scale)
    out[:, 1] = r2_approach(d_target, s.d_start, cfg.approach_radius_km, cfg.approach_margin_km,
                            cfg.r2_far, cfg.r2_near)
    out[:, 2] = cfg.r3_detected * ev.n_detected  # Eq. 33, once per radar that detected the UAV this step
    out[:, 3] = cfg.r4_located * ev.n_located  # Eq. 34, once per radar this UAV located first
    eff = ev.jam_effective
    if np.count_nonzero(eff):  # Eq. 35, for the radar this UAV jams
        out[:, 4] = cfg.r5_scale * eff * (1.0 - s.r_now[s.target] / s.scene.radar_range[s.target])
    else:
        out[:, 4] = 0.0
    out[:, 5] = cfg.r6_blocked * ev.blocked  # Eq. 36
    out[:, 6] = cfg.r7_path if path_opened else 0.0  # Eq. 37
    if not ev.all_live:
        out[~ev.live] = 0.0
    return out
