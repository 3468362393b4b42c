"""The update's speed work changes no numbers: flat parameter buffers, torch.compile and its eager fallback."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from common import losses
from common.flat import ALIGN, FlatParams
from common.learner import adam_step, make_learner, update
from common.networks import StackedCritic
from tests.test_learner import ECL, SPEC, random_batch


def test_parameters_live_in_one_padded_buffer_and_keep_their_shapes() -> None:
    critic = StackedCritic(SPEC, hidden=16, n_critics=2, dueling=True)
    shapes = {k: v.shape for k, v in critic.state_dict().items()}
    before = [p.detach().clone() for p in critic.parameters()]
    flat = FlatParams(critic)
    assert {k: v.shape for k, v in critic.state_dict().items()} == shapes
    assert flat.data.numel() % ALIGN == 0
    for p, old in zip(critic.parameters(), before, strict=True):
        assert torch.equal(p, old) and p.untyped_storage().data_ptr() == flat.data.untyped_storage().data_ptr()


def test_update_reuses_its_gradient_buffers_and_survives_a_set_to_none() -> None:
    state = make_learner(SPEC, ECL, seed=0)
    batch = random_batch(SPEC, 16)
    grads = {name: f.grad.data_ptr() for name, f in state.flat.items() if f.grad is not None}
    for _ in range(3):
        update(state, batch)
    assert {name: f.grad.data_ptr() for name, f in state.flat.items() if f.grad is not None} == grads
    state.critic.zero_grad(set_to_none=True)  # a caller detaching the grads must not silently stop learning
    before = state.flat["critic"].data.clone()
    update(state, batch)
    assert not torch.equal(before, state.flat["critic"].data)
    buffer = state.flat["critic"].grad.untyped_storage().data_ptr()
    assert all(p.grad.untyped_storage().data_ptr() == buffer for p in state.critic.parameters())


def test_a_module_moved_after_flattening_is_refused_not_silently_frozen() -> None:
    state = make_learner(SPEC, ECL, seed=0)
    for p in state.critic.parameters():
        p.data = p.data.clone()
    with pytest.raises(RuntimeError, match="flat buffer"):
        update(state, random_batch(SPEC, 8))


def test_the_direct_adam_step_gives_what_optimizer_step_gives() -> None:
    a, b = make_learner(SPEC, ECL, seed=0), make_learner(SPEC, ECL, seed=0)
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):
        g = torch.randn(a.flat["critic"].grad.shape, generator=gen)
        a.flat["critic"].grad.copy_(g)
        b.flat["critic"].grad.copy_(g)
        a.critic_opt.step()
        adam_step(b.critic_opt)
    assert torch.equal(a.flat["critic"].data, b.flat["critic"].data)
    sa, sb = a.critic_opt.state_dict()["state"][0], b.critic_opt.state_dict()["state"][0]
    assert all(torch.equal(sa[k], sb[k]) for k in ("step", "exp_avg", "exp_avg_sq"))


def _train(compiled: bool, cfg, steps: int) -> tuple[dict, np.ndarray, list[torch.Tensor]]:
    losses.set_compile(compiled)
    try:
        state = make_learner(SPEC, cfg, seed=4)
        for t in range(steps):
            _, metrics, prio = update(state, random_batch(SPEC, 16, seed=t))
        return metrics, prio, [p.detach().clone() for p in state.critic.parameters()]
    finally:
        losses.set_compile(False)


@pytest.mark.slow  # in `make test`, not `make test-fast` (it takes seconds)
def test_compiled_and_eager_updates_give_the_same_numbers() -> None:
    torch.set_num_threads(1)
    cfg = replace(ECL, target_noise=0.2)
    m_eager, p_eager, w_eager = _train(False, cfg, 6)
    m_comp, p_comp, w_comp = _train(True, cfg, 6)
    assert m_eager.keys() == m_comp.keys()
    np.testing.assert_allclose([m_comp[k] for k in m_eager], list(m_eager.values()), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(p_comp, p_eager, rtol=1e-4, atol=1e-5)
    for a, b in zip(w_comp, w_eager, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_a_failing_compile_falls_back_to_eager_with_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(fn, **_):
        def call(*args):
            raise RuntimeError("no C++ compiler")
        return call

    monkeypatch.setattr(torch, "compile", broken)
    monkeypatch.setattr(losses, "_compiled", {})
    m_eager, p_eager, _ = _train(False, ECL, 2)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        m_fallback, p_fallback, _ = _train(True, ECL, 2)
    assert any("running eager" in str(w.message) for w in seen)
    assert m_fallback == m_eager and np.array_equal(p_fallback, p_eager)
