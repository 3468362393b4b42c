"""rgb_array rendering and the Rerun 2-D view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from common.envs.maccsp import log_to_rerun, parallel_env
from common.envs.maccsp.scripted import scripted_policy


def _run_until(env, steps: int) -> dict:
    obs, _ = env.reset(seed=2)
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step(scripted_policy(env, obs))
    return obs


def test_rgb_array_frame() -> None:
    env = parallel_env(render_mode="rgb_array")
    env.reset(seed=2)
    first = env.render()
    assert first.shape == (400, 640, 3) and first.dtype == np.uint8
    _run_until(env, 100)
    last = env.render()
    assert env.sim.task_completed and not np.array_equal(first, last)
    # the open corridor is drawn in green
    green = (last[..., 1] > 200) & (last[..., 0] < 100) & (last[..., 2] < 120)
    assert green.sum() > 100
    with pytest.warns(UserWarning, match="render_mode"):
        assert parallel_env().render() is None  # no render_mode: warn, draw nothing


def test_jammed_discs_shrink_in_the_picture() -> None:
    env = parallel_env(render_mode="rgb_array")
    env.reset(seed=2)
    red_before = (env.render()[..., 0] > 60).sum()
    _run_until(env, 100)
    assert (env.render()[..., 0] > 60).sum() < red_before


def test_log_to_rerun_writes_the_scene(tmp_path: Path) -> None:
    env = parallel_env()
    rec = rr.RecordingStream("maccsp_test", recording_id="maccsp-render-test")
    path = tmp_path / "maccsp.rrd"
    rec.save(str(path))
    obs, _ = env.reset(seed=2)
    log_to_rerun(env, rec)
    while env.agents:
        obs, *_ = env.step(scripted_policy(env, obs))
        log_to_rerun(env, rec, entity="scene")
    rec.flush()
    rec.disconnect()
    entities = {str(ch.entity_path) for ch in RrdReader(str(path)).stream()}
    for name in ("radars/range_now", "radars/range_max", "radars/sites", "uavs", "uavs/heading", "jamming",
                 "path", "target", "pilot"):
        assert f"/maccsp/{name}" in entities and f"/scene/{name}" in entities, name
