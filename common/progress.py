"""Training progress bar: env steps, episodes/s and the recent mean reward per team (tqdm)."""

from __future__ import annotations

import sys
import time

from tqdm import tqdm


class ProgressBar:
    def __init__(self, total: int, start: int, enabled: bool = True) -> None:
        self._bar = tqdm(total=total, initial=start, unit="step", dynamic_ncols=True, file=sys.stderr,
                         disable=not enabled, smoothing=0.1)
        self._last_step, self._t0, self._episodes0 = start, time.monotonic(), None

    def update(self, step: int, episodes: int, team_rewards: dict[str, float]) -> None:
        if self._episodes0 is None:
            self._episodes0 = episodes - 1
        elapsed = max(time.monotonic() - self._t0, 1e-9)
        self._bar.update(step - self._last_step)
        self._last_step = step
        post = {"ep/s": f"{(episodes - self._episodes0) / elapsed:.1f}"}
        post.update({f"R[{t}]": f"{r:.2f}" for t, r in team_rewards.items()})
        self._bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        self._bar.close()
