"""The prepared GPU check: a population of seeds trained for a minute with its learner on the GPU, beside the
same population on the CPU in the same run; updates/s and member env steps/s of each, as a ratio.

    .venv/bin/python -m bench.gpu_population [--seconds 60] [--seeds 5]    (writes bench/results/gpu_population.json)

On a host where torch sees no GPU it says so, measures the CPU side only and records why the GPU side is
missing. The learner (networks, optimiser, update) runs on `algo.device`; envs, acting noise and replay stay
on the CPU, so the GPU pays per update for one host-to-device batch copy (pinned memory, non-blocking).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench/results/gpu_population.json"
CONFIG = "configs/simple_tag/matd3.yaml"
SETS = ["env.kwargs.backend=vecmpe", "train.total_steps=100000000", "train.eval_every=100000000",
        "train.checkpoint_every=100000000", "replay.capacity=200000"]


def train_for(device: str, seconds: float, seeds: int) -> dict:
    """Member env steps/s and population updates/s after the first updates, for `seconds` of training."""
    from bench.population_timing import build, clock

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        p = build(CONFIG, [*SETS, f"algo.device={device}"], range(seeds), Path(d))
        while p.pop.updates < 50:  # past warm-up and the first updates (and CUDA's lazy init)
            p.step()
        t = clock(p, seconds=seconds)
        p.close()
    dt = t.wall_s
    return {"device": device, "seeds": seeds, "seconds": round(dt, 1),
            "member_env_steps_per_s": round(t.member_steps_per_s, 1),
            "population_updates_per_s": round(t.updates_per_s, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.gpu_population")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)
    out: dict = {"config": CONFIG, "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "torch": torch.__version__,
                 "cpu": train_for("cpu", args.seconds / 2, args.seeds)}
    if torch.cuda.is_available():
        out["gpu_name"] = torch.cuda.get_device_name(0)
        out["cuda"] = train_for("cuda", args.seconds, args.seeds)
        out["cuda_over_cpu_updates"] = round(out["cuda"]["population_updates_per_s"]
                                             / out["cpu"]["population_updates_per_s"], 2)
    else:
        out["cuda"] = None
        out["note"] = ("no GPU: torch.cuda.is_available() is False on this host (CPU build of torch or no device); "
                       "the GPU figure is missing, not zero")
    print(json.dumps(out, indent=1))
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
