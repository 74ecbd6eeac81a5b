"""The paper's recurrent policy: shapes, state resets at episode starts, normaliser."""

from __future__ import annotations

import pytest
import torch

from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy, RunningNorm


def test_shapes_and_the_papers_architecture():
    policy = RecurrentPolicy()
    assert policy.lstm.num_layers == 3 and policy.lstm.hidden_size == 256 and policy.lstm.input_size == 63
    obs, starts = torch.randn(5, 4, 63), torch.zeros(5, 4, dtype=torch.bool)
    mean, value, (h, c) = policy(obs, starts, policy.initial_state(4))
    assert mean.shape == (5, 4, 7) and value.shape == (5, 4) and h.shape == (3, 4, 256)
    action, logprob, v, _ = policy.act(obs[0], starts[0], policy.initial_state(4))
    assert action.shape == (4, 7) and logprob.shape == (4,) and v.shape == (4,)


def test_episode_start_resets_the_hidden_state_mid_sequence():
    torch.manual_seed(0)
    policy = RecurrentPolicy(PolicyConfig(hidden=16))
    obs = torch.randn(6, 1, 63)
    starts = torch.zeros(6, 1, dtype=torch.bool)
    starts[3] = True
    mean, _, _ = policy(obs, starts, policy.initial_state(1))
    fresh, _, _ = policy(obs[3:], torch.ones(3, 1, dtype=torch.bool) & (torch.arange(3)[:, None] == 0),
                         policy.initial_state(1))
    torch.testing.assert_close(mean[3:], fresh)
    no_reset, _, _ = policy(obs, torch.zeros(6, 1, dtype=torch.bool), policy.initial_state(1))
    assert not torch.allclose(no_reset[3:], fresh)


@pytest.mark.parametrize("config", [PolicyConfig(hidden=16), PolicyConfig(hidden=16, grasp_features=True),
                                    PolicyConfig(hidden=16, ik_hint="pregrasp", hint_residual=True)])
def test_acting_one_step_is_the_forward_pass_on_that_step(config):
    """`act` computes the LSTM cells itself (faster on one step): same means, values, states and
    log-probabilities as `forward`, with episode starts resetting the state in some envs."""
    torch.manual_seed(2)
    policy = RecurrentPolicy(config)
    obs = torch.randn(4, 63)
    obs[:, 3::7] += 1.0
    policy.update_obs_norm(obs + 0.1 * torch.randn(4, 63))
    starts = torch.tensor([True, False, False, True])
    state = tuple(torch.randn(3, 4, 16) for _ in range(2))
    mean, value, (h, c) = policy(obs[None], starts[None], state)
    action, logprob, v, (h1, c1) = policy.act(obs, starts, state, deterministic=True)
    torch.testing.assert_close(action, mean[0])
    torch.testing.assert_close(v, value[0])
    torch.testing.assert_close((h1, c1), (h, c))
    torch.testing.assert_close(logprob, policy.distribution(mean[0]).log_prob(mean[0]).sum(-1))


def test_running_norm_matches_batch_statistics():
    norm = RunningNorm(3, clip=100.0)
    data = torch.randn(1000, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 0.0])
    for part in data.split(100):
        norm.update(part)
    torch.testing.assert_close(norm.mean, data.mean(0), atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False), atol=1e-3, rtol=1e-3)


def test_span_wise_lstm_equals_the_step_by_step_recurrence():
    """Resets at different steps in different envs: the span-wise forward must match stepping."""
    torch.manual_seed(1)
    policy = RecurrentPolicy(PolicyConfig(hidden=16))
    obs = torch.randn(8, 3, 63)
    starts = torch.zeros(8, 3, dtype=torch.bool)
    starts[2, 0] = starts[5, 1] = starts[5, 2] = starts[0, 1] = True
    state = tuple(torch.randn(3, 3, 16) for _ in range(2))
    mean, value, final = policy(obs, starts, state)
    step_means, step_state = [], state
    for t in range(8):
        m, _, step_state = policy(obs[t:t + 1], starts[t:t + 1], step_state)
        step_means.append(m)
    torch.testing.assert_close(mean, torch.cat(step_means))
    torch.testing.assert_close(final[0], step_state[0])


def test_weight_arrays_round_trip_and_reject_a_foreign_network():
    a, b = RecurrentPolicy(PolicyConfig(hidden=16)), RecurrentPolicy(PolicyConfig(hidden=16))
    a.update_obs_norm(torch.randn(50, 63))
    b.load_arrays(a.arrays())
    for name, value in a.state_dict().items():
        torch.testing.assert_close(b.state_dict()[name], value)
    with pytest.raises(ValueError, match="shape"):
        RecurrentPolicy(PolicyConfig(hidden=32)).load_arrays(a.arrays())
    with pytest.raises(ValueError, match="missing"):
        b.load_arrays({k: v for k, v in a.arrays().items() if k != "log_std"})


def test_the_normaliser_floor_keeps_a_nearly_constant_input_from_exploding():
    """Task 2's demos hold the facing error almost constant; a small deviation must stay small."""
    data = torch.zeros(100, 2)
    data[:, 1] = torch.linspace(-1.0, 1.0, 100)
    floored, bare = RunningNorm(2, clip=10.0, min_std=0.01), RunningNorm(2, clip=10.0)
    floored.update(data)
    bare.update(data)
    probe = torch.tensor([[0.05, 0.5]])
    assert floored(probe)[0, 0] == pytest.approx(5.0, rel=1e-3)  # 0.05 / the floor
    assert bare(probe)[0, 0] == 10.0  # clipped: any deviation is "10 sigma"
    assert floored(probe)[0, 1] == pytest.approx(bare(probe)[0, 1])  # a varying input is untouched


def test_a_sampled_action_gets_the_gaussians_log_probability():
    torch.manual_seed(3)
    policy = RecurrentPolicy(PolicyConfig(hidden=16, init_log_std=-1.0))
    obs, starts = torch.randn(5, 63), torch.ones(5, dtype=torch.bool)
    action, logprob, _, _ = policy.act(obs, starts, policy.initial_state(5))
    mean, _, _ = policy(obs[None], starts[None], policy.initial_state(5))
    torch.testing.assert_close(logprob, policy.distribution(mean[0]).log_prob(action).sum(-1))
    assert not torch.allclose(action, mean[0])  # sampled, not the mean
