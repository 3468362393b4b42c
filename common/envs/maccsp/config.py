"""Every constant of the MACCSP scene in one frozen dataclass, each with its unit.

The paper (Sec. 4.2) gives the models' forms but almost none of their numbers: the map, the number of UAVs,
speeds, radar ranges and periods and the episode length are ours. Keeping them in one place means a run's
config file can override any of them (`MaccspEnv(max_cycles=50, n_uavs=3)`) and docs/maccsp.md can list them.
Distances are in km, times in s, frequencies in GHz, angles in degrees unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Default blue layout: a forward screen of four radars across the whole map height, two inner radars on the
# approach and one behind the target. Unjammed, the discs form a wall from the top edge to the bottom edge.
_RADAR_XY = ((8.0, -18.0), (8.0, -6.0), (8.0, 6.0), (8.0, 18.0), (22.0, -7.0), (22.0, 7.0), (36.0, 0.0))
_RADAR_RANGE = (11.0, 9.0, 9.0, 11.0, 8.0, 8.0, 7.0)
_RADAR_FAST = (False, True, False, True, False, True, False)
_RADAR_PERIOD = (12.0, 10.0, 8.0, 10.0, 15.0, 10.0, 10.0)
_RADAR_FREQ = (0.6, 3.0, 9.0, 20.0, 0.4, 12.0, 25.0)


@dataclass(frozen=True)
class MaccspConfig:
    """Scene, model and reward constants. Sequences over radars must all have the same length (n_radars)."""

    # --- episode -------------------------------------------------------------------------------------------
    n_uavs: int = 4  # red UAVs = agents uav_0..uav_{n-1}; the paper does not say, 4 jam the 3 route radars + 1
    max_cycles: int = 100  # steps before truncation (100 steps x 10 s = 1000 s of flight)
    dt_s: float = 10.0  # simulated seconds per env step
    factored_actions: bool = False  # False: Discrete(5*3*3*4*3*n_radars); True: MultiDiscrete of the 6 fields
    terminate_on_success: bool = True  # end the episode (all agents terminated) when the pilot's path opens
    remove_dead_agents: bool = False  # True: a UAV at zero flight time leaves env.agents at once (terminated);
    #                                   False: it stays, inert, with zero reward, until the episode ends
    # --- map -----------------------------------------------------------------------------------------------
    map_width_km: float = 80.0  # x in [-w/2, w/2]; red starts left, blue right
    map_height_km: float = 50.0  # y in [-h/2, h/2]
    uav_start_x_km: float = -34.0  # x of the red swarm at reset
    uav_start_spacing_km: float = 4.0  # vertical spacing of the swarm's column at reset
    uav_start_jitter_km: float = 1.0  # uniform +- jitter of each start coordinate
    pilot_start_km: tuple[float, float] = (-38.0, 0.0)  # the pilot behind the swarm (path start)
    target_km: tuple[float, float] = (30.0, 0.0)  # the blue protected unit (path goal)
    strike_radius_km: float = 4.0  # the pilot's weapon range: the path must reach a point this close to target
    # --- blue radars ---------------------------------------------------------------------------------------
    radar_xy_km: tuple[tuple[float, float], ...] = _RADAR_XY  # nominal radar positions
    radar_range_km: tuple[float, ...] = _RADAR_RANGE  # maximum (unjammed) detection distance D_blue
    radar_fast_scan: tuple[bool, ...] = _RADAR_FAST  # True: rapid scan (Eq. 26-29); False: slow (Eq. 23-25)
    radar_period_s: tuple[float, ...] = _RADAR_PERIOD  # t_search of slow-scan radars (Eq. 24); unused if fast
    radar_freq_ghz: tuple[float, ...] = _RADAR_FREQ  # carrier frequencies used when not randomised
    randomize_frequencies: bool = True  # at reset draw each radar's frequency log-uniformly in a random band
    layout_jitter_km: float = 1.0  # uniform +- jitter of each radar coordinate at reset
    range_jitter_frac: float = 0.05  # uniform +- relative jitter of each maximum range at reset
    band_edges_ghz: tuple[float, float, float, float] = (0.03, 1.0, 15.0, 30.0)  # low | medium | high band
    # --- red flight (Table 8) ------------------------------------------------------------------------------
    speeds_kmps: tuple[float, float, float] = (0.05, 0.10, 0.15)  # low, medium, high ground speed
    turn_deg: float = 45.0  # heading change of "left"/"right"; "backward" turns 180 deg
    flight_time_s: float = 1500.0  # full "remaining flight time" (life value, Table 10)
    speed_cost: tuple[float, float, float] = (0.8, 1.0, 1.3)  # flight-time used per second, by speed (hover: low)
    jam_cost: tuple[float, float, float, float] = (0.0, 0.1, 0.2, 0.3)  # extra flight time per s, by intensity
    # --- red reconnaissance (Eq. 22) -----------------------------------------------------------------------
    recon_range_km: float = 20.0  # range at which a radar in the sensor sector is located w.p. 0.5 per step
    recon_offsets_deg: tuple[float, float, float] = (45.0, 0.0, -45.0)  # left-front, front, right-front
    recon_half_angle_deg: float = 45.0  # half-width of the sensor sector around the look direction
    # --- red jamming (Eq. 30, suppression reading) ---------------------------------------------------------
    jam_power: tuple[float, float, float, float] = (0.0, 0.5, 1.0, 2.0)  # W_d at jam_ref_km, by intensity
    jam_ref_km: float = 10.0  # reference distance of jam_power; received power falls as (ref/d)^2
    jam_min_km: float = 1.0  # distances below this count as this (near-field clamp)
    jam_range_km: float = 30.0  # a jammer farther than this from its target radar has no effect
    jam_requires_located: bool = True  # a radar can only be jammed once the swarm has located it
    suppress_alpha: float = 1.0  # alpha of Eq. 30 for radar suppression
    suppress_beta: float = 2.0  # beta of Eq. 30 for radar suppression
    suppress_sigma: float = 1.0  # sigma_d of Eq. 30: the radar's jamming tolerance, in jam_power units
    max_shrink: float = 0.8  # a fully suppressed radar keeps (1 - max_shrink) of its maximum range
    # --- blue detection (Eq. 23-29) ------------------------------------------------------------------------
    slow_pulses: int = 3  # n0 = n of Eq. 25: pulses integrated per contact
    slow_threshold: float = 13.8  # Y0 of Eq. 25 (= -ln 1e-6, a false-alarm probability of 1e-6)
    slow_edge_pd: float = 0.5  # P_dt of one contact at the edge of the current detection disc (sets SNR)
    fast_edge_rate_per_s: float = math.log(2.0) / 10.0  # U per second at the disc edge (sets C of Eq. 27)
    min_range_km: float = 0.2  # X0 and R below this count as this (keeps Eq. 28 finite over a radar)
    # --- blue interception (Eq. 30, blocking reading) ------------------------------------------------------
    block_alpha: float = 0.2  # alpha of Eq. 30 for blocking a detected UAV
    block_beta: float = 0.5  # beta: P = 1 - exp(-alpha * ((R_now/d)^4)^beta)
    block_damage: float = 0.5  # fraction of full flight time a block costs
    # --- rewards (Eq. 31-38) -------------------------------------------------------------------------------
    comm_range_km: float = 15.0  # C of Eq. 31: inter-UAV communication distance
    r1_scale: float = 100.0  # Eq. 31
    approach_radius_km: float = 20.0  # D_blue of Eq. 32: radius of the defended zone around the target
    approach_margin_km: float = 2.0  # the "2" of Eq. 32's branch condition
    r2_far: float = 500.0  # Eq. 32, first branch
    r2_near: float = 100.0  # Eq. 32, second branch
    r3_detected: float = -10.0  # Eq. 33, per radar that detects the UAV in a step
    r4_located: float = 20.0  # Eq. 34, per radar the UAV locates first (once per radar and episode)
    r5_scale: float = 1000.0  # Eq. 35
    r6_blocked: float = -100.0  # Eq. 36
    r7_path: float = 100.0  # Eq. 37, once per episode, to every live UAV, when the path first opens
    reward_scale: float = 1.0  # multiplies the Eq. 38 sum
    # --- path test -----------------------------------------------------------------------------------------
    grid_cell_km: float = 1.0  # side of a cell of the occupancy grid the path search runs on
    path_margin_km: float = 0.5  # a cell is free iff its centre is > R_now + margin from every radar
    path_cert_slack_km: float = 1.0  # speed only: a blocked answer is first sought at radii shrunk by this

    def __post_init__(self) -> None:
        n = len(self.radar_xy_km)
        for name in ("radar_range_km", "radar_fast_scan", "radar_period_s", "radar_freq_ghz"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} has {len(getattr(self, name))} entries, radar_xy_km has {n}")
        if n < 1 or self.n_uavs < 1 or self.max_cycles < 1:
            raise ValueError("need at least one radar, one UAV and one cycle")
        if self.path_margin_km < 0.5 * self.grid_cell_km:
            raise ValueError("path_margin_km must be >= grid_cell_km / 2 for the corridor guarantee")
        if not 0.0 <= self.max_shrink < 1.0:
            raise ValueError("max_shrink must be in [0, 1)")
        hw, hh = self.half_extent
        for name in ("pilot_start_km", "target_km"):
            x, y = getattr(self, name)
            if abs(x) > hw or abs(y) > hh:
                raise ValueError(f"{name} {(x, y)} lies outside the map")
        edges = self.band_edges_ghz
        if not all(a < b for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError("band_edges_ghz must increase")

    @property
    def n_radars(self) -> int:
        return len(self.radar_xy_km)

    @property
    def half_extent(self) -> tuple[float, float]:
        return 0.5 * self.map_width_km, 0.5 * self.map_height_km
