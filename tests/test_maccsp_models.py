"""Eq. 22-30 against hand-computed values: detection falls with range, jamming needs the right band."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.envs.maccsp import models
from common.envs.maccsp.config import MaccspConfig

U1 = np.array([1.0 + 0j])  # heading +x, used for hovering UAVs


def _pot(z0: complex, z1: complex, dt: float, radius: float | None = None) -> tuple[float, float | None]:
    full, clip = models.segment_potentials(np.array([z0]), np.array([z1]), np.array([0j]), dt, U1,
                                           radius=None if radius is None else np.array([radius]), x_min=0.01)
    return float(full[0, 0]), (None if clip is None else float(clip[0, 0]))


def test_eq28_closed_form_symmetric_pass() -> None:
    # X0 = 5 km, s from -5 to +5 at V = 0.1 km/s: [(phi1-phi0) + (sin 2phi1 - sin 2phi0)/2] / (2 V X0^3)
    # = (pi/2 + 1) / 25
    full, _ = _pot(-5 + 5j, 5 + 5j, dt=100.0)
    assert full == pytest.approx((math.pi / 2 + 1) / 25, rel=1e-12)
    assert full == pytest.approx(0.10283185307, rel=1e-9)
    s = np.linspace(-5, 5, 200001)  # and it is the integral of R^-4 dt
    assert full == pytest.approx(np.trapezoid((25 + s**2) ** -2, s) / 0.1, rel=1e-8)


def test_eq28_clipped_to_the_detection_disc() -> None:
    # a 20 km pass at X0 = 5 through a disc of radius 5*sqrt(2): only the chord |s| <= 5 counts
    full, clip = _pot(-10 + 5j, 10 + 5j, dt=200.0, radius=5 * math.sqrt(2))
    assert clip == pytest.approx((math.pi / 2 + 1) / 25, rel=1e-12)
    assert full == pytest.approx(2 * (math.atan(2) + 0.4) / 25, rel=1e-12)  # 0.12057
    _, outside = _pot(-10 + 5j, 10 + 5j, dt=200.0, radius=4.9)
    assert outside == 0.0


def test_hovering_potential_is_dt_over_r4() -> None:
    # exact up to (eps / R)^2 and the X0 clamp (x_min = 0.01 km here: (0.01 / 10)^2 relative)
    full, clip = _pot(10 + 0j, 10 + 0j, dt=10.0, radius=12.0)
    assert full == pytest.approx(10.0 / 1e4, rel=1e-5) and clip == pytest.approx(full)
    side, _ = _pot(10j, 10j, dt=10.0)  # hovering abeam rather than on the line of flight
    assert side == pytest.approx(10.0 / 1e4, rel=1e-8)
    assert _pot(10 + 0j, 10 + 0j, dt=10.0, radius=9.0)[1] == pytest.approx(0.0, abs=1e-15)


def test_eq22_red_detection_probability_falls_with_range() -> None:
    r0, dt = 20.0, 10.0
    c = models.recon_constant(r0, dt)
    p = [float(models.potential_probability(c * dt / d**4)) for d in (10.0, 20.0, 40.0)]
    assert p[1] == pytest.approx(0.5)
    assert p[0] == pytest.approx(1 - 2.0**-16)
    assert p[2] == pytest.approx(1 - 2.0 ** (-1 / 16)) and p[2] == pytest.approx(0.042397, rel=1e-4)


def test_eq25_swerling_values() -> None:
    assert float(models.slow_scan_pdt(np.array(10.0), 1, 13.8)) == pytest.approx(math.exp(-13.8 / 11))
    assert float(models.slow_scan_pdt(np.array(10.0), 3, 13.8)) == pytest.approx(0.684147566, rel=1e-8)
    s_edge = models.edge_snr(3, 13.8, 0.5)
    assert float(models.slow_scan_pdt(np.array(s_edge), 3, 13.8)) == pytest.approx(0.5, abs=1e-9)
    snr = s_edge * np.linspace(1, 1e4, 500)
    p = models.slow_scan_pdt(snr, 3, 13.8)
    assert np.all(np.diff(p) > 0) and p[-1] < 1.0  # rises with SNR inside the disc, stays a probability


def test_eq23_eq24_slow_scan_accumulates_contacts() -> None:
    assert float(models.slow_scan_probability(np.array(0.5), np.array(2.0))) == pytest.approx(0.75)
    assert float(models.slow_scan_probability(np.array(0.2), np.array(3.0))) == pytest.approx(0.488)
    assert float(models.slow_scan_probability(np.array(0.9), np.array(0.0))) == 0.0
    m = models.contacts_in_step(0.0, 10.0, np.array([4.0, 12.0, 10.0]), np.array([0.0, 3.0, 9.5]))
    assert m.tolist() == [2.0, 1.0, 1.0]
    assert models.contacts_in_step(10.0, 10.0, np.array([12.0]), np.array([3.0])).tolist() == [0.0]


def test_slow_scan_detection_falls_with_range() -> None:
    cfg = MaccspConfig()
    s_edge = models.edge_snr(cfg.slow_pulses, cfg.slow_threshold, cfg.slow_edge_pd)
    r_now = 9.0
    d = np.array([1.0, 3.0, 6.0, 8.9, 9.0, 9.1, 20.0])
    pdt = models.slow_scan_pdt(s_edge * (r_now / d) ** 4, cfg.slow_pulses, cfg.slow_threshold) * (d <= r_now)
    assert np.all(np.diff(pdt) <= 0) and pdt[0] > 0.99
    assert pdt[4] == pytest.approx(cfg.slow_edge_pd) and pdt[5] == 0.0 and pdt[6] == 0.0


def test_fast_scan_detection_falls_with_range() -> None:
    # Eq. 29: P = 1 - exp(-U); parallel passes farther from the radar gather less potential
    k, r = math.log(2) / 10, 9.0
    p = []
    for x0 in (6.0, 7.5, 8.5, 9.5):
        _, clip = _pot(-0.5 + x0 * 1j, 0.5 + x0 * 1j, dt=10.0, radius=r)
        p.append(float(models.potential_probability(k * r**4 * clip)))
    assert 1.0 > p[0] > p[1] > p[2] > 0.0 and p[3] == 0.0
    assert float(models.potential_probability(np.array(1.0))) == pytest.approx(1 - math.exp(-1))


def test_eq30_sign_fixed_probability() -> None:
    assert float(models.eq30_probability(np.array(0.0), 1.0, 2.0)) == 0.0
    assert float(models.eq30_probability(np.array(1.0), 1.0, 2.0)) == pytest.approx(1 - math.exp(-1))
    assert float(models.eq30_probability(np.array(2.0), 1.0, 2.0)) == pytest.approx(1 - math.exp(-4))
    p = models.eq30_probability(np.linspace(0, 10, 50), 0.3, 1.5)
    assert np.all((p >= 0) & (p <= 1)) and np.all(np.diff(p) > 0)


def test_block_probability_grows_inside_the_disc() -> None:
    p = models.block_probability(np.array([[9.0, 4.5]]), np.array([9.0, 9.0]), 0.2, 0.5)
    assert p[0].tolist() == pytest.approx([1 - math.exp(-0.2), 1 - math.exp(-0.8)])


def _jam(d_km: float, intensity: int, band: int, radar_band: int = 1, active: bool = True) -> float:
    cfg = MaccspConfig()
    power, _ = models.jamming(np.array([0j]), np.array([0]), np.array([intensity]), np.array([band]),
                              np.array([active]), np.array([d_km + 0j]), np.array([radar_band]),
                              np.asarray(cfg.jam_power), cfg.jam_ref_km, cfg.jam_min_km, cfg.jam_range_km)
    r_now, _ = models.jammed_range(np.array([9.0]), power, cfg.suppress_sigma, cfg.suppress_alpha,
                                   cfg.suppress_beta, cfg.max_shrink)
    return float(r_now[0])


def test_jamming_shrinks_radius_only_with_matching_band() -> None:
    # W = P_level (10 km / d)^2; P = 1 - exp(-W^2); R = 9 (1 - 0.8 P)
    assert _jam(10.0, 3, 1) == pytest.approx(9 * (1 - 0.8 * (1 - math.exp(-4))))  # 1.9319
    assert _jam(10.0, 2, 1) == pytest.approx(4.448731976)
    assert _jam(10.0, 1, 1) == pytest.approx(7.407365638)
    for wrong in (0, 2):
        assert _jam(10.0, 3, wrong) == 9.0
    assert _jam(10.0, 0, 1) == 9.0
    assert _jam(20.0, 3, 1) == pytest.approx(_jam(10.0, 1, 1))  # (ref/d)^2 falloff
    assert _jam(31.0, 3, 1) == 9.0  # beyond jam_range_km
    assert _jam(10.0, 3, 1, active=False) == 9.0  # e.g. not located yet


def test_two_jammers_add_power() -> None:
    cfg = MaccspConfig()
    power, eff = models.jamming(np.array([0j, 0j]), np.array([0, 0]), np.array([1, 1]), np.array([2, 2]),
                                np.array([True, True]), np.array([10 + 0j]), np.array([2]),
                                np.asarray(cfg.jam_power), 10.0, 1.0, 30.0)
    assert power.tolist() == [1.0] and eff.tolist() == [True, True]


def test_band_edges() -> None:
    edges = MaccspConfig().band_edges_ghz
    f = np.array([0.03, 0.99, 1.0, 14.9, 15.0, 30.0])
    assert models.band_index(f, edges).tolist() == [0, 0, 1, 1, 2, 2]


def test_sector_mask() -> None:
    z = np.array([0j, 0j, 0j])
    radars = np.array([10 - 1j, 10 + 11j, -10 + 0j])  # at -5.7, +47.7 and 180 deg
    rel = z[:, None] - radars[None, :]
    looks = np.radians([0.0, 45.0, -45.0])  # front, left-front, right-front of heading 0
    seen = models.sector_mask(rel, np.abs(rel), looks, math.cos(math.radians(45)))
    assert seen.tolist() == [[True, False, False], [False, True, False], [True, False, False]]
