"""Several hosts, emulated with network namespaces: the cluster trains across veth links, and a worker whose
link goes down and comes back rejoins while the others keep training.

Layout (tests/netns_util.py): `router` (bridge 10.77.0.1, the router service), `learn` (buffer, learner),
`workers` (w0, w1), `edge` (w2, the worker whose link is cut). Every service is started as deploy/multihost.md
says, with `ip netns exec <ns> python -m services.<svc> --config ... --set cluster.router=tcp/10.77.0.1:<port>
--set cluster.allow_remote=true`; shared memory is switched off so every byte crosses the veths, and the lease
is 3 s so a dead link is noticed quickly. A probe session inside the router namespace reads status and
liveliness. Skipped only when `ip netns add` is not permitted.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.netns_util import ROUTER_IP, Probe, Topology, netns_unavailable, stop_process
from tests.test_cluster import CONFIG, SMALL

ROOT = Path(__file__).resolve().parents[1]
PORT = 7447
RUN = "mhost"
LEASE_MS = 3000
PLACEMENT = [("router", "router", "0"), ("learn", "buffer", "0"), ("learn", "learner", "0"),
             ("workers", "rollout", "w0"), ("workers", "rollout", "w1"), ("edge", "rollout", "w2")]

pytestmark = pytest.mark.skipif(bool(reason := netns_unavailable()), reason=f"no network namespaces: {reason}")


def service_argv(service: str, instance: str, runs_dir: Path, extra_sets: list[str]) -> list[str]:
    sets = [*SMALL, f"run_id={RUN}", f"runs_dir={runs_dir}", f"cluster.router=tcp/{ROUTER_IP}:{PORT}",
            "cluster.allow_remote=true", "cluster.max_unacked=4",
            f"cluster.zenoh_extra={{transport/link/tx/lease: {LEASE_MS}, transport/shared_memory/enabled: false}}",
            *extra_sets]
    return [sys.executable, "-m", f"services.{service}", "--config", str(ROOT / CONFIG), "--instance", instance,
            *[x for s in sets for x in ("--set", s)]]


def poll(check: Callable[[], Any], timeout: float, what: str, interval: float = 0.5) -> Any:
    """Call `check` until it returns something truthy (errors count as not yet); bounded in time and count."""
    deadline = time.monotonic() + timeout
    last: Exception | None = None
    for _ in range(int(timeout / interval) + 2):
        try:
            value = check()
            if value:
                return value
        except (RuntimeError, KeyError, TypeError) as exc:
            last = exc
        if time.monotonic() > deadline:
            break
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what} (last error: {last})")


def acked(probe: Probe, worker: str) -> int:
    """Batches of `worker` the buffer has acknowledged, i.e. stored (acks are sent only after insertion)."""
    st = probe.status("rollout", worker)
    return int(st["batches_sent"]) - int(st["unacked"])


def test_training_across_namespaces_survives_a_worker_link_outage(tmp_path: Path) -> None:
    logs: dict[str, Path] = {}
    with Topology(["learn", "workers", "edge"]) as topo:
        procs = {}
        probe = None
        try:
            for host, service, instance in PLACEMENT:
                name = f"{service}-{instance}"
                logs[name] = tmp_path / f"{name}.log"
                with open(logs[name], "wb") as log:
                    procs[name] = topo.popen(host, service_argv(service, instance, tmp_path, []), cwd=ROOT,
                                             stdout=log, stderr=log)
            probe = Probe(topo, "router", f"tcp/{ROUTER_IP}:{PORT}", RUN)
            workers = ("w0", "w1", "w2")
            poll(lambda: probe.status("learner")["updates"] >= 20
                 and all(probe.status("rollout", w)["policy_version"] >= 2 for w in workers)
                 and probe.status("buffer")["workers_seen"] >= 3,
                 timeout=150, what="training with weights reaching every worker across the links")
            # 1. pull w2's cable: the router drops its session after the lease, the others keep training
            before = {"updates": probe.status("learner")["updates"], "w2_acked": acked(probe, "w2"),
                      "inserts": probe.status("buffer")["inserts_total"]}
            topo.set_link("edge", up=False)
            t_down = time.monotonic()
            poll(lambda: f"ecl/{RUN}/alive/rollout/w2" not in probe.alive(), timeout=LEASE_MS / 1000 + 15,
                 what="the router dropping w2 after its lease")
            dropped_after = time.monotonic() - t_down
            with pytest.raises(RuntimeError):
                probe.status("rollout", "w2")
            poll(lambda: probe.status("learner")["updates"] >= before["updates"] + 20, timeout=30,
                 what="learner updates advancing while w2 is cut off")
            assert probe.status("rollout", "w0")["policy_version"] >= 2
            time.sleep(max(0.0, 2 * LEASE_MS / 1000 - (time.monotonic() - t_down)))  # let w2 notice too
            # 2. plug it back: w2 reconnects, is reachable again, and the buffer stores its batches again
            topo.set_link("edge", up=True)
            t_up = time.monotonic()
            poll(lambda: f"ecl/{RUN}/alive/rollout/w2" in probe.alive(), timeout=45, what="w2's liveliness token")
            rejoined_after = time.monotonic() - t_up
            poll(lambda: acked(probe, "w2") >= before["w2_acked"] + 3, timeout=45,
                 what="the buffer storing (acknowledging) w2's batches again")
            after = {"updates": probe.status("learner")["updates"], "inserts": probe.status("buffer")["inserts_total"]}
            assert after["updates"] > before["updates"] and after["inserts"] > before["inserts"]
            buf = probe.status("buffer")
            assert buf["rejected"] == 0, buf["last_rejection"]
            print(f"\nw2 dropped {dropped_after:.1f} s after link down, rejoined {rejoined_after:.1f} s after link up;"
                  f" learner {before['updates']} -> {after['updates']} updates, w2 acked {before['w2_acked']} -> "
                  f"{acked(probe, 'w2')}")
            for name, proc in procs.items():
                assert proc.poll() is None, f"{name} exited early:\n{logs[name].read_text()[-2000:]}"
        finally:
            if probe is not None:
                probe.close()
            order = ["rollout-w2", "rollout-w1", "rollout-w0", "learner-0", "buffer-0", "router-0"]
            codes = {n: stop_process(procs[n]) for n in order if n in procs}
    assert all(code == 0 for code in codes.values()), {n: (c, logs[n].read_text()[-1500:]) for n, c in codes.items()
                                                         if c != 0}
