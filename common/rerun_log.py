"""Rerun helpers: one recording per service per run, the Q-versus-return blueprint, and a reader for tests.

Every process of a run logs with the same application id and recording id (the run id), so the viewer merges
`runs/<run>/*.rrd` into one recording. Each process writes its own file; when `ECL_RERUN_URL` is set (the
`make viewer` viewer's gRPC address) the same data also streams there live. Entity paths:

    /eval/<agent>/q_estimate, /eval/<agent>/true_return   one time-series view per agent
    /eval/rmse/<agent>, /eval/bias/<agent>                 overestimation figures
    /reward/<team>                                         episode reward per team (training episodes)
    /eval_reward/<team>                                    greedy evaluation reward per team
    /losses/<name>                                         learner losses
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

APP_ID = "ecl-mad3pg"
Q_COLOR = [31, 119, 180]
RETURN_COLOR = [214, 39, 40]


def blueprint(agents: tuple[str, ...], teams: tuple[str, ...]) -> rrb.Blueprint:
    """Q estimate and true return in one view per agent, plus rewards per team and the RMSE."""
    per_agent = [rrb.TimeSeriesView(origin=f"/eval/{a}", name=f"{a}: Q estimate vs true return") for a in agents]
    others = [
        rrb.TimeSeriesView(origin="/reward", name="episode reward per team (training)"),
        rrb.TimeSeriesView(origin="/eval_reward", name="greedy evaluation reward per team"),
        rrb.TimeSeriesView(origin="/eval/rmse", name="Q RMSE per agent"),
        rrb.TimeSeriesView(origin="/losses", name="losses"),
    ]
    del teams  # the reward view's origin covers every team
    return rrb.Blueprint(rrb.Grid(*per_agent, *others), collapse_panels=True)


def open_recording(path: Path, run_id: str, agents: tuple[str, ...] = (), teams: tuple[str, ...] = ()
                   ) -> rr.RecordingStream:
    """A recording that saves to `path` (and streams to $ECL_RERUN_URL if set). With `agents`, it also carries
    the Q-versus-return blueprint and series styles (only one process per run should send the blueprint)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=run_id)
    sinks: list = [rr.FileSink(str(path))]
    url = os.environ.get("ECL_RERUN_URL")
    if url:
        sinks.append(rr.GrpcSink(url))
    rec.set_sinks(*sinks, default_blueprint=blueprint(agents, teams) if agents else None)
    for a in agents:
        rec.log(f"eval/{a}/q_estimate", rr.SeriesLines(colors=[Q_COLOR], names="Q estimate", widths=2), static=True)
        rec.log(f"eval/{a}/true_return", rr.SeriesLines(colors=[RETURN_COLOR], names="true return", widths=2),
                static=True)
    return rec


def log_scalars(rec: rr.RecordingStream, step: int, values: dict[str, float], timeline: str = "step") -> None:
    """Log {entity: value} at `step` on `timeline` (env steps by default); non-finite values are skipped."""
    rec.set_time(timeline, sequence=int(step))
    for entity, value in values.items():
        if value is not None and np.isfinite(value):
            rec.log(entity, rr.Scalars(float(value)))


def eval_scalars(summary: dict, view: str) -> dict[str, float]:
    """Flatten an overestimation summary into entity -> value for `log_scalars`."""
    out: dict[str, float] = {}
    for agent, fig in summary["q"].get(view, {}).items():
        out[f"eval/{agent}/q_estimate"] = fig["q_estimate"]
        out[f"eval/{agent}/true_return"] = fig["true_return"]
        out[f"eval/rmse/{agent}"] = fig["rmse"]
        out[f"eval/bias/{agent}"] = fig["bias"]
    for team, r in summary["reward_per_team"].items():
        out[f"eval_reward/{team}"] = r
    if "task_completion" in summary:
        out["eval/task_completion"] = summary["task_completion"]
    return out


def read_scalars(path: Path | str, entity: str, timeline: str = "step") -> tuple[np.ndarray, np.ndarray]:
    """Read one scalar series back from an .rrd file: (timeline values, scalars), sorted by time."""
    from rerun.chunk import RrdReader

    idx, vals = [], []
    chunks = RrdReader(str(path)).stream().filter(content=entity, is_static=False, components="Scalars:scalars")
    for ch in chunks:
        rb = ch.to_record_batch()
        if timeline in rb.schema.names:
            idx.append(rb.column(timeline).to_numpy())
            vals += [v[0] if isinstance(v, list) else v for v in rb.column("Scalars:scalars").to_pylist()]
    if not idx:
        return np.zeros(0, np.int64), np.zeros(0)
    i = np.concatenate(idx)
    v = np.asarray(vals, np.float64)
    order = np.argsort(i, kind="stable")
    return i[order], v[order]
