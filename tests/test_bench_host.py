"""The host calibration every benchmark record carries (bench/host.py): three positive, finite rates."""

from __future__ import annotations

import math

from bench.host import calibrate


def test_calibrate_reports_the_three_host_rates():
    host = calibrate(seconds=0.05)
    assert set(host) == {"python_mloops_per_s", "baddbmm_gflops", "mpe2_tag_steps_per_s"}
    assert all(math.isfinite(v) and v > 0 for v in host.values())
