"""A module's parameters and gradients as views of one flat buffer each: one Adam kernel, one zero, one lerp.

The stacked networks have a dozen small tensors each; per-tensor optimiser, zeroing and Polyak steps cost more
Python and dispatch than arithmetic at batch 64. `FlatParams` moves every parameter into one buffer (the
module's parameters become views of it, so forward, `state_dict` and `load_state_dict` are unchanged) and
gives each a gradient view of a second buffer, which backward accumulates into in place. The optimiser sees
one parameter, `flat.param`, that shares the buffer.

The buffer is padded to a multiple of `ALIGN` elements: fused Adam rounds its vector body and its scalar
tail differently, and with no tail each element's arithmetic is the same whatever its position, so a seed
trained in a population of any size gets bitwise the numbers it gets alone.
"""

from __future__ import annotations

import torch
from torch import nn

ALIGN = 64


class FlatParams:
    """Every parameter of `module` moved into `self.data` (padded); gradients in `self.grad` when trained."""

    def __init__(self, module: nn.Module, trainable: bool = True) -> None:
        self.params = list(module.parameters())
        if not self.params:
            raise ValueError("module has no parameters")
        first = self.params[0]
        sizes = [p.numel() for p in self.params]
        total = -(-sum(sizes) // ALIGN) * ALIGN
        self.data = torch.zeros(total, dtype=first.dtype, device=first.device)
        self.offsets = [sum(sizes[:j]) for j in range(len(sizes))]
        with torch.no_grad():
            for p, view in zip(self.params, self.views(self.data), strict=True):
                view.copy_(p)
                p.data = view
        self.param = nn.Parameter(self.data, requires_grad=trainable)
        self.grad = torch.zeros_like(self.data) if trainable else None
        self._grads = self.views(self.grad) if trainable else []
        if trainable:
            self.param.grad = self.grad

    def views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """`flat` (shaped like `self.data`, e.g. an Adam moment) cut into tensors shaped like the parameters."""
        return [flat[o : o + p.numel()].view_as(p) for o, p in zip(self.offsets, self.params, strict=True)]

    def zero_grad(self) -> None:
        """Zero the gradient buffer and (re)attach every parameter's view of it (robust to a set_to_none)."""
        self._check()
        self.grad.zero_()
        for p, g in zip(self.params, self._grads, strict=True):
            p.grad = g
        self.param.grad = self.grad

    def set_grads(self, grads: list[torch.Tensor]) -> None:
        """Write one gradient per parameter (in parameter order) into the gradient buffer, in one copy."""
        self._check()
        used = self.offsets[-1] + self.params[-1].numel()
        torch.cat([g.reshape(-1) for g in grads], out=self.grad[:used])
        for p, g in zip(self.params, self._grads, strict=True):
            p.grad = g
        self.param.grad = self.grad

    def _check(self) -> None:
        if self.params[0].data_ptr() != self.data.data_ptr():
            raise RuntimeError("a parameter no longer lives in its flat buffer (module moved or deep-copied "
                               "after it was flattened): rebuild the learner")
