"""GAE on tiny episodes whose returns are known by hand, over gamma and lambda."""

from __future__ import annotations

import pytest
import torch

from ms_rcgrasp.rl.gae import compute_gae


def _run(rewards, values, terminated, truncated, trunc_values, last, gamma, lam):
    col = lambda xs, dtype=torch.float32: torch.tensor(xs, dtype=dtype)[:, None]  # noqa: E731
    adv, ret = compute_gae(col(rewards), col(values), col(terminated, torch.bool), col(truncated, torch.bool),
                           col(trunc_values), torch.tensor([last], dtype=torch.float32), gamma, lam)
    return adv[:, 0], ret[:, 0]


@pytest.mark.parametrize("gamma,lam", [(0.99, 0.95), (0.9, 1.0), (0.5, 0.0)])
def test_lambda_one_gives_discounted_returns_and_zero_gives_td(gamma, lam):
    rewards, values = [1.0, 2.0, 3.0], [0.5, 0.2, 0.1]
    adv, ret = _run(rewards, values, [False, False, True], [False] * 3, [0.0] * 3, 9.0, gamma, lam)
    # the episode terminates at the last step: nothing after it, whatever last_value says
    mc = [1 + gamma * 2 + gamma**2 * 3, 2 + gamma * 3, 3.0]
    td = [1 + gamma * 0.2 - 0.5, 2 + gamma * 0.1 - 0.2, 3 - 0.1]
    if lam == 1.0:
        torch.testing.assert_close(ret, torch.tensor(mc))
    if lam == 0.0:
        torch.testing.assert_close(adv, torch.tensor(td))
    torch.testing.assert_close(adv[-1], torch.tensor(3 - 0.1))


def test_truncation_bootstraps_from_the_final_observations_value():
    adv, _ = _run([1.0], [0.0], [False], [True], [10.0], 99.0, 0.9, 0.95)
    assert adv.item() == pytest.approx(1 + 0.9 * 10.0)


def test_advantages_do_not_leak_across_episode_boundaries():
    # episode 1: one step, terminated; episode 2: one step, chunk ends (bootstrap from last_value)
    adv, _ = _run([1.0, 5.0], [0.0, 0.0], [True, False], [False, False], [0.0, 0.0], 2.0, 0.9, 1.0)
    assert adv[0].item() == pytest.approx(1.0)
    assert adv[1].item() == pytest.approx(5 + 0.9 * 2.0)


def test_a_termination_bootstraps_from_its_absorbing_state_value():
    col = lambda xs, dtype=torch.float32: torch.tensor(xs, dtype=dtype)[:, None]  # noqa: E731
    rewards, values = [1.0, 2.0], [0.0, 0.0]
    adv, ret = compute_gae(col(rewards), col(values), col([False, True], torch.bool), col([False, False], torch.bool),
                           col([0.0, 0.0]), torch.tensor([7.0]), 0.9, 1.0, terminal_values=col([0.0, 10.0]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([1 + 0.9 * (2 + 0.9 * 10), 2 + 0.9 * 10]))
