"""The red and blue sensing and jamming models of Sec. 4.2 (Eq. 22-30), vectorised over UAVs x radars.

Pure functions of arrays: the simulator calls each once per step on (n_uavs, n_radars) arrays, and the unit
tests check them against hand-computed values. Positions are complex numbers x + iy [km], which halves the
number of numpy calls per step (the env is bound by per-call overhead, not arithmetic). Where the printed
equations are ambiguous the reading we chose is stated next to the equation number (docs/maccsp.md too).
"""

from __future__ import annotations

import math

import numpy as np

HOVER_EPS_KM = 1e-3  # a hovering UAV integrates over this tiny segment (exact to O((eps/R)^2): dt / R^4)


def cos2_bracket(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Eq. 28's bracket (phi1 - phi0) + (sin 2phi1 - sin 2phi0) / 2 for along-track limits a <= b [km].

    tan(phi) = s / X0. Written as (D - sin D) + 2 cos^2(S/2) sin D with D = phi1 - phi0 (from arctan2 of
    the limits' difference) and S = phi0 + phi1, which keeps full relative precision when the bracket is
    tiny (short steps, flight almost straight at or away from the radar) instead of cancelling.
    """
    t0, t1 = a / x0, b / x0
    d = np.arctan2((b - a) / x0, 1.0 + t0 * t1)
    c = np.cos(0.5 * (np.arctan(t0) + np.arctan(t1)))
    d_minus_sin = np.where(d < 1e-3, d**3 * (1.0 / 6.0 - d * d / 120.0), d - np.sin(d))
    return d_minus_sin + 2.0 * c * c * np.sin(d)


def segment_potentials(z0: np.ndarray, z1: np.ndarray, rz: np.ndarray, dt: float, heading_u: np.ndarray,
                       radius: np.ndarray | None = None, x_min: float = 0.2, full: bool = True
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Integral of R(t)^-4 dt [s/km^4] while each UAV flies straight from z0 to z1 in dt (Eq. 27-28).

    z0, z1: (n,) complex km; rz: (m,) complex radar positions; heading_u: (n,) unit complex direction
    used for hovering UAVs. Returns (full, clipped), each (n, m) or None: `full` over the whole step
    (Eq. 27), `clipped` over the part of the step inside the disc of `radius` (m,) around each radar (a
    radar integrates only inside its current detection range; Eq. 26 with that cut-off).
    Eq. 28: with X0 the distance of the flight line from the radar and y0 + V t = X0 tan(phi), the integral
    is [(phi1 - phi0) + (sin 2phi1 - sin 2phi0) / 2] / (2 V X0^3). X0 is clamped to `x_min` so a pass
    straight over a radar stays finite; a hovering UAV counts as moving HOVER_EPS_KM along its heading,
    centred on its position (so the result is dt / R^4 to O((eps / R)^2)).
    """
    dz = z1 - z0
    length = np.abs(dz)
    moving = length > HOVER_EPS_KM
    u = np.where(moving, dz / np.maximum(length, HOVER_EPS_KM), heading_u)
    length = np.maximum(length, HOVER_EPS_KM)
    start = z0 - (0.5 * HOVER_EPS_KM) * ~moving * u  # a hover segment is centred on the UAV
    w = (start[:, None] - rz[None, :]) * np.conj(u)[:, None]
    s0 = w.real
    x0 = np.maximum(np.abs(w.imag), x_min)
    s1 = s0 + length[:, None]
    lo, hi = [], []
    if full:
        lo.append(s0)
        hi.append(s1)
    if radius is not None:
        h = np.sqrt(np.maximum(radius[None, :] ** 2 - x0 * x0, 0.0))
        a = np.maximum(s0, -h)
        lo.append(a)
        hi.append(np.maximum(np.minimum(s1, h), a))
    f = cos2_bracket(np.stack(lo), np.stack(hi), x0)
    scale = dt / (2.0 * length[:, None] * x0**3)  # 1 / (2 V X0^3), V = length / dt
    out_full = f[0] * scale if full else None
    out_clip = f[-1] * scale if radius is not None else None
    return out_full, out_clip


def recon_constant(recon_range_km: float, dt: float) -> float:
    """C of Eq. 22 [km^4/s] such that a UAV hovering at `recon_range_km` locates the radar w.p. 0.5 per step."""
    return math.log(2.0) * recon_range_km**4 / dt


def potential_probability(potential: np.ndarray) -> np.ndarray:
    """P = 1 - exp(-U): Eq. 22 (red locating a radar, U = C * integral) and Eq. 26/29 (rapid-scan radar)."""
    return -np.expm1(-potential)


def sector_mask(rel: np.ndarray, dist: np.ndarray, look: np.ndarray, cos_half: float) -> np.ndarray:
    """(n, m) bool: radar j lies within the sensor sector of UAV i.

    rel = z_uav[:, None] - z_radar[None, :] (complex km), dist = |rel|, look (n,) the look direction [rad]
    (heading + the chosen offset), cos_half = cos of the sector's half-width. Tests bearing . look >=
    cos(half) * distance, so no arctan is needed.
    """
    dot = -(rel * np.exp(-1j * look)[:, None]).real  # bearing to the radar = -rel
    return dot >= cos_half * dist


def slow_scan_pdt(snr: np.ndarray, n_pulses: int, threshold: float) -> np.ndarray:
    """Eq. 25: P_dt = ((n0 S + 1) / (n0 S))^(n-1) * exp(-Y0 / (n0 S + 1)), with n0 = n pulses per contact.

    This is the Swerling-I detection probability of n non-coherently integrated pulses (exact for n = 1,
    the usual approximation for n > 1, valid when n*S >> 1). S is the single-pulse SNR (linear), Y0 the
    detection threshold. Clipped to [0, 1]; the env only evaluates it inside the current detection disc,
    where n*S >= n*S_edge is large enough for the approximation (see `edge_snr`).
    """
    ns = n_pulses * np.maximum(snr, 1e-12)
    p = ((ns + 1.0) / ns) ** (n_pulses - 1) * np.exp(-threshold / (ns + 1.0))
    return np.minimum(p, 1.0)


def edge_snr(n_pulses: int, threshold: float, edge_pd: float) -> float:
    """The single-pulse SNR at which Eq. 25 gives `edge_pd` (bisection on log SNR; Eq. 25 rises with S there)."""
    lo, hi = 1e-3, 1e6
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if float(slow_scan_pdt(np.array(mid), n_pulses, threshold)) < edge_pd:
            lo = mid
        else:
            hi = mid
    return hi


def slow_scan_probability(pdt: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Eq. 23: P_D = 1 - prod_{i=1..m} (1 - P_dt) over the m contacts of the period (same P_dt each contact)."""
    return 1.0 - (1.0 - pdt) ** contacts


def contacts_in_step(t0: float, dt: float, period: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Eq. 24: m = floor(t / t_search) contacts since the radar started, differenced over [t0, t0 + dt).

    `phase` (s) is where in its scan cycle each radar was at t = 0 (drawn at reset).
    """
    return np.floor((t0 + dt + phase) / period) - np.floor((t0 + phase) / period)


def eq30_probability(ratio: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """Eq. 30 with the sign fixed: P = 1 - exp(-alpha * (W_d / sigma_d)^beta), `ratio` = W_d / sigma_d >= 0.

    As printed, exp{+alpha W^beta / sigma^beta} makes P negative; the negative exponent is the usual form of
    a jamming-suppression (and interception) probability and rises from 0 to 1 with the power ratio.
    """
    return -np.expm1(-alpha * np.maximum(ratio, 0.0) ** beta)


def band_index(freq_ghz: np.ndarray, edges_ghz: tuple[float, ...]) -> np.ndarray:
    """Band (0 low, 1 medium, 2 high) whose [lower, upper) interval holds each frequency; the top edge is in 2."""
    inner = np.asarray(edges_ghz[1:-1], dtype=np.float64)
    return np.searchsorted(inner, np.asarray(freq_ghz), side="right").astype(np.int64)


def jamming(z: np.ndarray, target: np.ndarray, intensity: np.ndarray, band: np.ndarray, active: np.ndarray,
            rz: np.ndarray, radar_band: np.ndarray, jam_power: np.ndarray, ref_km: float,
            min_km: float, range_km: float) -> tuple[np.ndarray, np.ndarray]:
    """Received jamming power per radar, W_d of Eq. 30 [jam_power units], and which UAVs jam effectively.

    UAV i puts jam_power[intensity_i] * (ref / d)^2 on its target radar, but only if it is `active` (alive,
    target located when required), its intensity is > 0, its band covers the radar's frequency and d is
    within range. Powers of several jammers on one radar add. Returns (W (m,), effective (n,) bool).
    """
    eff = active & (intensity > 0) & (band == radar_band[target])
    if not np.count_nonzero(eff):  # nobody jams with a matching band: skip the geometry
        return np.zeros(rz.shape[0]), eff
    d = np.abs(z - rz[target])
    eff &= d <= range_km
    w = jam_power[intensity] * eff * (ref_km / np.maximum(d, min_km)) ** 2
    return np.bincount(target, weights=w, minlength=rz.shape[0]), eff


def jammed_range(r_max: np.ndarray, power: np.ndarray, sigma: float, alpha: float, beta: float,
                 max_shrink: float) -> tuple[np.ndarray, np.ndarray]:
    """Real-time detection range under jamming: R_now = R_max * (1 - max_shrink * P_suppress) (Eq. 30).

    P_suppress (Eq. 30, W_d = received jamming power, sigma_d = the radar's tolerance) is used as the
    expected degree of suppression, so the range shrinks smoothly and deterministically with jamming power.
    Returns (R_now, P_suppress).
    """
    p_sup = eq30_probability(power / sigma, alpha, beta)
    return r_max * (1.0 - max_shrink * p_sup), p_sup


def block_probability(dist: np.ndarray, r_now: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """Eq. 30, interception reading: P that a radar which detected a UAV blocks (hits) it.

    W_d / sigma_d = (R_now / d)^4: the echo power the radar receives from the UAV relative to the power at
    its current detection edge (radar equation), so the risk grows as the UAV goes deeper into the disc.
    """
    ratio = (r_now[None, :] / np.maximum(dist, 1e-6)) ** 4
    return eq30_probability(ratio, alpha, beta)
