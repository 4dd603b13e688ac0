"""ImaginationEnv with real components: Ant task, a real MuJoCo dataset, a tiny world model, rsl-rl PPO."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from envs.collection.collect import CollectConfig, runner_config
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.env import ImaginationEnv
from mopo.imagination.episodes import END_CAUSES
from mopo.imagination.events import EventsConfig
from mopo.imagination.factory import make_imagination_env
from mopo.policy.mopo_config import MopoConfig
from worldmodel.base.config import from_dict, load_config, replace, to_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.base.safe_load import load_weights_only
from worldmodel.evaluation.reference import measure_reference


def random_actions(env: ImaginationEnv, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(env.num_envs, env.num_actions, generator=generator) * 2 - 1


def encode_history(env: ImaginationEnv, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Hidden after the first history - 1 pairs and the raw last state of the spans starting at ``rows``."""
    batch = env.windows.rows(rows.numpy(), env.config.history)
    _, hidden = env.model.encode(batch.states[:, :-1], batch.actions[:, :-1])
    return hidden, env.normalizer.denormalize_states(batch.states[:, -1])


def test_shapes_dtypes_and_describe(make_env) -> None:
    env = make_env()
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs["policy"].shape == (8, 105) and obs["policy"].dtype == torch.float32
    obs, rewards, dones, extras = env.step(random_actions(env))
    assert obs["policy"].shape == (8, 105)
    assert rewards.shape == (8,) and rewards.dtype == torch.float32
    assert dones.shape == (8,) and dones.dtype == torch.long
    assert extras["time_outs"].dtype == torch.bool and extras["terminated"].dtype == torch.bool
    for key in ("raw_reward", "penalty", "uncertainty_per_env"):
        assert extras[key].shape == (8,)
    assert extras["uncertainty"] is extras["uncertainty_per_env"]  # the name the gym adapter reads
    assert extras["next_state"].shape == (8, 105) and extras["action"].shape == (8, 8)
    assert {
        "/imagination/raw_reward",
        "/imagination/penalty",
        "/imagination/batch_mean_uncertainty_disagreement",
        "/imagination/batch_mean_uncertainty_over_u_ref",
        "/imagination/episode_length",
        "/imagination/out_of_range_terminations",
    } <= set(extras["log"])
    assert env.max_episode_length == 20 and env.episode_length_buf.dtype == torch.long
    info = env.describe()
    assert info["penalty_lambda"] == 1.0 and info["uncertainty"] == "disagreement"
    # a random-weight model records no threshold or validation metrics: u_ref is measured on its windows
    assert info["penalty"]["mode"] == "normalized" and info["penalty"]["u_ref_source"]["source"] == "measured_at_load"
    assert info["penalty"]["u_ref"] > 0 and "z-units^2" in info["penalty"]["units"]
    assert info["imagination"]["episode_length"] == 20 and env.cfg == info
    with pytest.raises(ValueError, match=r"actions must have shape \(8, 8\)"):
        env.step(torch.zeros(8, 7))


def test_reward_is_the_task_reward_and_penalty_is_lambda_u_over_u_ref(make_env, task) -> None:
    plain, penalized = make_env(penalty_lambda=0.0), make_env(penalty_lambda=2.0)
    raw = make_env(penalty_lambda=2.0, penalty="raw")
    u_ref = penalized.penalty.reference.value
    assert torch.equal(plain.state, penalized.state)
    for step in range(3):
        state = plain.state.clone()
        actions = random_actions(plain, step)
        _, r0, d0, e0 = plain.step(actions)
        _, r2, d2, e2 = penalized.step(actions)
        _, r_raw, _, _ = raw.step(actions)
        total, terms = task.reward(state, e0["action"], e0["next_state"])
        torch.testing.assert_close(sum(terms.values()), total)
        # a step the guard rejected earns the data's worst per-step reward instead of the clamped state's
        total = torch.where(e0["rejected"], torch.full_like(total, plain.reward_floor), total)
        torch.testing.assert_close(r0, total)
        assert torch.equal(e0["uncertainty"], e2["uncertainty"]) and (e0["uncertainty"] > 0).all()
        torch.testing.assert_close(r0 - r2, 2.0 * e0["uncertainty"] / u_ref)
        torch.testing.assert_close(r0 - r_raw, 2.0 * e0["uncertainty"])
        assert torch.equal(d0, d2)


@pytest.mark.parametrize("uncertainty", ["disagreement", "max_std"])
@pytest.mark.parametrize("prediction", ["random_head", "mean", "sample"])
def test_prediction_and_uncertainty_modes(make_env, uncertainty, prediction) -> None:
    env = make_env(uncertainty=uncertainty, prediction=prediction, termination="either")
    state, hidden, heads = env.state.clone(), env.hidden.clone(), env.head.clone()
    _, rewards, _, extras = env.step(random_actions(env))
    normalizer = env.normalizer
    members, _ = env.model.step(
        hidden, normalizer.normalize_states(state), normalizer.normalize_actions(extras["action"])
    )
    expected_u = (
        members.mean.var(dim=0, unbiased=False).mean(dim=-1)
        if uncertainty == "disagreement"
        else (members.log_std.exp().norm(dim=-1).amax(dim=0))
    )
    guard_causes = torch.tensor(
        [END_CAUSES.index("nonfinite_terminations"), END_CAUSES.index("out_of_range_terminations")]
    )
    rejected = torch.isin(extras["end_cause"], guard_causes)  # the guard rejected the prediction: u at the bound
    expected_u = torch.where(rejected, torch.full_like(expected_u, env.penalty.max_uncertainty), expected_u)
    torch.testing.assert_close(extras["uncertainty"], expected_u)
    own = members.mean[heads, torch.arange(env.num_envs)]
    expected = {"random_head": own, "mean": members.mean.mean(dim=0)}.get(prediction)
    if expected is not None:
        clamped = torch.clamp(normalizer.denormalize_states(expected), env.state_low, env.state_high)
        torch.testing.assert_close(extras["next_state"], clamped)
    else:
        assert not torch.allclose(extras["next_state"], normalizer.denormalize_states(own))
    assert torch.isfinite(rewards).all()


def test_start_states_are_real_histories_with_warmed_hidden(make_env, ant_dataset) -> None:
    env = make_env()
    hidden, state = encode_history(env, env.start_row)
    torch.testing.assert_close(env.hidden, hidden)
    torch.testing.assert_close(env.state, state)
    rows = env.start_row.numpy() + env.config.history - 1
    np.testing.assert_allclose(env.state.numpy(), ant_dataset.states[rows], rtol=1e-5, atol=1e-5)
    assert not torch.equal(env.hidden, torch.zeros_like(env.hidden))


def test_auto_reset_touches_only_done_envs(make_env, identity_world_model) -> None:
    env = make_env(model=identity_world_model, episode_length=5, range_margin=math.inf)
    env.episode_length_buf = torch.tensor([4, 0, 4, 0, 0, 0, 4, 0])
    resetting = torch.tensor([True, False, True, False, False, False, True, False])
    state, hidden, rows = env.state.clone(), env.hidden.clone(), env.start_row.clone()
    _, _, dones, extras = env.step(torch.zeros(8, 8))
    assert torch.equal(dones.bool(), resetting) and torch.equal(extras["time_outs"], resetting)
    assert not extras["terminated"].any()
    torch.testing.assert_close(extras["next_state"], state)  # the identity model predicts the current state
    _, stepped = env.model.step(
        hidden, env.normalizer.normalize_states(state), env.normalizer.normalize_actions(torch.zeros(8, 8))
    )
    keep = ~resetting
    assert torch.equal(env.start_row[keep], rows[keep])
    torch.testing.assert_close(env.hidden[:, keep], stepped[:, keep])
    torch.testing.assert_close(env.state[keep], state[keep])
    assert not torch.equal(env.start_row[resetting], rows[resetting])
    warmed, start = encode_history(env, env.start_row[resetting])
    torch.testing.assert_close(env.hidden[:, resetting], warmed)
    torch.testing.assert_close(env.state[resetting], start)
    assert torch.equal(env.episode_length_buf, torch.where(resetting, 0, 1))


def test_reset_with_given_histories_and_time_out_at_episode_length(make_env, identity_world_model) -> None:
    env = make_env(model=identity_world_model, episode_length=3, range_margin=math.inf)
    histories = env.windows.rows(np.array([env.start_row[0].item()] * 2), env.config.history)
    before = env.state.clone()
    env.reset(torch.tensor([5, 6]), histories)
    torch.testing.assert_close(env.state[5], before[0])
    torch.testing.assert_close(env.state[6], before[0])
    assert torch.equal(env.state[:5], before[:5])
    with pytest.raises(ValueError, match="histories must have states"):
        env.reset(torch.tensor([1]), histories)
    for step in range(1, 4):
        _, _, dones, extras = env.step(torch.zeros(8, 8))
        assert bool(extras["time_outs"].all()) == (step == 3) and bool(dones.all()) == (step == 3)
    assert torch.equal(env.episode_length_buf, torch.zeros(8, dtype=torch.long))
    assert extras["log"]["/imagination/episode_length"].tolist() == [3.0] * 8
    assert env.termination_counts()["horizon_time_outs"] == 8
    assert env.episode_summary()["episodes"] == 8 and env.episode_summary()["episode_length_mean"] == 3.0


def leaving_env(make_env, identity_world_model, task, **changes: object) -> ImaginationEnv:
    """Eight envs of the identity model (which stays where it is) at lambda = 0; env 2 starts far outside the data."""
    env = make_env(model=identity_world_model, range_margin=0.5, penalty_lambda=0.0, **changes)
    histories = env.sample_histories(1)
    histories.states[0, -1, task.layout.joint_pos.start] += 1e4  # far outside the data, finite
    env.reset(torch.tensor([2]), histories)
    return env


def test_out_of_range_states_end_as_time_outs_that_earn_the_datas_worst_step(
    make_env, identity_world_model, task, train_windows
) -> None:
    env = leaving_env(make_env, identity_world_model, task)
    _, rewards, dones, extras = env.step(torch.zeros(8, 8))
    assert dones.tolist() == [0, 0, 1, 0, 0, 0, 0, 0]
    assert extras["time_outs"].tolist() == dones.bool().tolist() and not extras["terminated"].any()
    assert extras["rejected"].tolist() == dones.bool().tolist()
    assert extras["log"]["/imagination/out_of_range_terminations"].item() == 1.0
    assert env.termination_counts()["out_of_range_terminations"] == 1
    assert (extras["next_state"] <= env.state_high).all() and torch.isfinite(rewards).all()
    recorded = train_windows.dataset.rewards[
        np.concatenate(
            [
                np.arange(start, start + length - 1)
                for start, length in zip(
                    train_windows.dataset.segment_starts[train_windows.segment_ids],
                    train_windows.dataset.segment_lengths[train_windows.segment_ids],
                    strict=True,
                )
            ]
        )
    ]
    assert env.reward_floor == pytest.approx(float(np.min(recorded)))  # the worst step the training data shows
    assert rewards[2].item() == pytest.approx(env.reward_floor) and (rewards[2] <= rewards).all()
    assert env.describe()["rejected_step"] == {"end": "time_out", "reward": env.reward_floor}

    old = leaving_env(make_env, identity_world_model, task, rejected_end="termination")
    _, _, dones, extras = old.step(torch.zeros(8, 8))
    assert extras["terminated"].tolist() == dones.bool().tolist() == [0, 0, 1, 0, 0, 0, 0, 0]
    assert old.describe()["rejected_step"] == {"end": "termination", "reward": None}


@pytest.mark.parametrize("rejected_end", ["time_out", "termination"])
def test_ppo_gains_nothing_by_leaving_the_data(make_env, identity_world_model, task, tmp_path, rejected_end) -> None:
    """rsl-rl's own PPO, one step: env 2 leaves the data, the others stay (the identity model), lambda = 0, and
    the critic says every state is worth c < 0 (a policy that does not walk yet earns negative rewards). The
    one-step target of staying is r + gamma c; of leaving, the stored (bootstrapped) reward. With the time-out
    leaving is worse than every staying env; with the termination it is better: the free exit PPO learned."""
    env = leaving_env(make_env, identity_world_model, task, rejected_end=rejected_end)
    config = runner_config(CollectConfig(num_envs=8, iterations=1, num_steps_per_env=4, tensorboard=False))
    config["actor"]["hidden_dims"] = config["critic"]["hidden_dims"] = [16]
    runner = OnPolicyRunner(env, config, log_dir=str(tmp_path), device="cpu")
    ppo, value = runner.alg, -5.0
    last = [m for m in ppo.critic.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(value)
    obs = env.get_observations()
    ppo.act(obs)
    obs, rewards, dones, extras = env.step(torch.zeros(8, 8))
    ppo.process_env_step(obs, rewards, dones, extras)
    stored = ppo.storage.rewards[0].squeeze(-1)
    stay = rewards + ppo.gamma * value  # not done: the next state's value follows
    staying = torch.arange(8) != 2
    assert torch.equal(stored[staying], rewards[staying])
    if rejected_end == "time_out":
        assert stored[2].item() == pytest.approx(env.reward_floor + ppo.gamma * value)
        assert (stored[2] < stay[staying]).all()
    else:
        assert stored[2].item() == pytest.approx(rewards[2].item())  # terminal: the future is cut to 0
        assert (stored[2] > stay[staying]).all()


def test_nonfinite_predictions_never_reach_ppo(make_env) -> None:
    env = make_env()
    env.hidden[:, 3] = math.nan  # one env's recurrent state is corrupted
    state = env.state.clone()
    obs, rewards, dones, extras = env.step(random_actions(env))
    assert dones[3] == 1 and extras["log"]["/imagination/nonfinite_terminations"].item() == 1.0
    assert torch.equal(extras["next_state"][3], state[3]) and extras["uncertainty"][3] == env.penalty.max_uncertainty
    for tensor in (obs["policy"], rewards, extras["uncertainty"], extras["next_state"], env.hidden):
        assert torch.isfinite(tensor).all()

    broken = copy.deepcopy(env.world_model)
    with torch.no_grad():
        broken.model.head[-1].weight.mul_(1e38)  # every prediction overflows to inf / nan
    env = make_env(model=broken)
    for _ in range(3):
        obs, rewards, dones, extras = env.step(torch.full((8, 8), 1e30))  # huge actions are clipped
        assert dones.all() and torch.isfinite(obs["policy"]).all() and torch.isfinite(rewards).all()
        assert (extras["action"] == 1.0).all()
    assert env.termination_counts()["nonfinite_terminations"] == 24


def test_learned_termination_needs_a_head(make_env, world_model) -> None:
    headless = copy.deepcopy(world_model)
    headless.model.has_termination = False
    with pytest.raises(ConfigError, match="termination head"):
        make_env(model=headless, termination="learned")
    with pytest.raises(ConfigError, match="prediction"):
        ImaginationConfig(prediction="best")


def test_same_seed_same_rollout(make_env) -> None:
    runs = []
    for _ in range(2):
        env = make_env(prediction="sample", episode_length=2)
        runs.append([env.step(random_actions(env, i))[1] for i in range(4)])
    for a, b in zip(*runs, strict=True):
        assert torch.equal(a, b)


def assert_a_restored_env_steps_on_exactly(make: Callable[[], ImaginationEnv], path: Path) -> None:
    """Steps an env past resets, saves its state_dict (weights-only readable), restores it into a fresh env of the
    same config, and checks both step on bit for bit, episode bookkeeping included. As rsl-rl's runner does, the
    original acts on its last step's observation and the restored one on its first ``get_observations()``, which
    must be that observation (with the events' observation noise, a fresh call would draw new noise)."""
    original, restored = make(), make()
    for i in range(5):  # past time-outs: resets have drawn starts, heads and context
        last, _, _, _ = original.step(random_actions(original, i))
    torch.save(original.state_dict(), path)
    restored.load_state_dict(load_weights_only(path, "imagination state", "ImaginationEnv.state_dict"))
    assert torch.equal(restored.get_observations()["policy"], last["policy"])
    for i in range(5, 12):
        (obs_a, reward_a, done_a, extras_a), (obs_b, reward_b, done_b, extras_b) = (
            env.step(random_actions(env, i)) for env in (original, restored)
        )
        assert torch.equal(obs_a["policy"], obs_b["policy"]) and torch.equal(reward_a, reward_b)
        assert torch.equal(done_a, done_b) and torch.equal(original.start_row, restored.start_row)
        assert extras_a["log"].keys() == extras_b["log"].keys()
        for key, value in extras_a["log"].items():
            assert torch.equal(value, extras_b["log"][key]), key
    assert original.episode_summary() == restored.episode_summary()


@pytest.mark.parametrize("feedback", ["mean", "per_head"])
def test_a_restored_state_steps_on_exactly_as_the_original(make_env, world_model, feedback, tmp_path) -> None:
    model = copy.deepcopy(world_model)
    model.model.config = replace(model.model.config, feedback=feedback)  # per_head: E member streams
    assert_a_restored_env_steps_on_exactly(
        lambda: make_env(model=model, prediction="sample", episode_length=3, seed=3), tmp_path / "state.pt"
    )


def test_a_state_of_another_size_is_refused_naming_the_shapes(make_env) -> None:
    saved = make_env(num_envs=4).state_dict()
    with pytest.raises(ValueError, match=r"saved state has shape \(4, 105\), this env's is \(8, 105\)"):
        make_env().load_state_dict(saved)


def test_the_compiled_step_gives_the_eager_numbers(make_env) -> None:
    eager, compiled = make_env(episode_length=3), make_env(episode_length=3, compile_step=True)
    for i in range(5):  # past a time-out, so resets (eager history encoding) run between compiled steps
        actions = random_actions(eager, i)
        obs_e, reward_e, done_e, extras_e = eager.step(actions)
        obs_c, reward_c, done_c, extras_c = compiled.step(actions)
        assert torch.equal(done_e, done_c)
        # fused kernels round differently from eager ops: float32 differences of a few ulps (seen: < 1e-6)
        for a, b in ((obs_e["policy"], obs_c["policy"]), (reward_e, reward_c), (eager.hidden, compiled.hidden)):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(extras_e["uncertainty"], extras_c["uncertainty"], rtol=1e-4, atol=1e-7)
    assert compiled.describe()["imagination"]["compile_step"] is True


def test_make_imagination_env_uses_the_models_data(world_model, task) -> None:
    env = make_imagination_env(ImaginationConfig(num_envs=4, device="cpu", start_split="val"), world_model, task)
    assert env.num_envs == 4 and env.describe()["start_segments"] >= 1


def test_rsl_rl_ppo_trains_in_imagination_and_reloads(make_env, tmp_path) -> None:
    env = make_env(num_envs=16, episode_length=12)
    config = runner_config(CollectConfig(num_envs=16, iterations=2, num_steps_per_env=8, tensorboard=False))
    config["actor"]["hidden_dims"] = config["critic"]["hidden_dims"] = [32]
    runner = OnPolicyRunner(env, config, log_dir=str(tmp_path), device="cpu")
    runner.learn(2)
    path = tmp_path / "policy.pt"
    runner.save(str(path), infos={"imagination": env.describe()})
    fresh = OnPolicyRunner(make_env(num_envs=16, episode_length=12), config, log_dir=None, device="cpu")
    infos = fresh.load(str(path))
    assert infos["imagination"]["penalty_lambda"] == 1.0
    obs = env.get_observations()
    torch.testing.assert_close(fresh.get_inference_policy()(obs), runner.get_inference_policy()(obs))


def test_the_penalty_is_bounded_at_max_penalty_ratio_u_ref(make_env) -> None:
    penalty = make_env(penalty_lambda=2.0).penalty
    u_ref = penalty.reference.value
    u = torch.tensor([0.5, 1.0, 100.0, 1e30]) * u_ref
    # lambda * u / u_ref below the bound, lambda * 100 at and above it
    torch.testing.assert_close(penalty(u), torch.tensor([1.0, 2.0, 200.0, 200.0]))
    assert penalty.clipped(u).tolist() == [False, False, False, True] and penalty.max_penalty == pytest.approx(200.0)


def test_exploding_predictions_give_ppo_bounded_rewards(make_env, world_model, train_windows) -> None:
    """Members 1 and 2 predict 1e6 times their residual: finite, far out of the data; member 0 stays sane."""
    honest_u_ref = make_env().penalty.reference.value
    exploding = copy.deepcopy(world_model)
    exploding.reference = measure_reference(world_model.model, train_windows, 2)  # stored as training ends: sane
    with torch.no_grad():
        exploding.model.head[-1].weight[1:].mul_(1e6)
    env = make_env(model=exploding, penalty_lambda=2.0)
    bound = env.penalty.max_penalty
    assert env.penalty.reference.value == honest_u_ref and bound == pytest.approx(200.0)
    clipped = 0.0
    for step in range(4):
        _, rewards, _, extras = env.step(random_actions(env, step))
        assert torch.isfinite(rewards).all()
        # unbounded, lambda * u / u_ref would be about 1e12 here
        assert (extras["uncertainty"] / honest_u_ref).max() > 1e6
        assert (extras["penalty"] <= bound * (1 + 1e-6)).all()  # float32 rounding of (lambda / u_ref) * u
        assert (rewards.abs() <= extras["raw_reward"].abs().max() + bound * (1 + 1e-6)).all()
        clipped += extras["log"]["/imagination/penalty_clipped"].item()
    counts = env.termination_counts()
    # envs that drew member 0 observe in-range states whose u (the members' disagreement) is clipped; the others
    # are out of range, rejected, and get u at the bound without counting as clipped
    assert clipped > 0 and counts["out_of_range_terminations"] > 0


def test_the_old_horizon_key_is_refused_with_the_new_name_and_saved_configs_upgrade() -> None:
    """``imagination.horizon`` (the episode time-out) became ``imagination.episode_length``."""
    with pytest.raises(ConfigError, match="'horizon' is now 'episode_length'"):
        load_config(MopoConfig, None, ["imagination.horizon=12"])
    with pytest.raises(ConfigError, match="'horizon' is now 'episode_length'"):
        from_dict(ImaginationConfig, {"horizon": 12})
    current = to_dict(MopoConfig(imagination=ImaginationConfig(episode_length=12)))
    renamed = {("horizon" if key == "episode_length" else key): value for key, value in current["imagination"].items()}
    assert "horizon" in renamed and upgrade(MopoConfig, {**current, "imagination": renamed}) == current


def test_events_a_task_cannot_have_are_refused(make_env) -> None:
    with pytest.raises(ConfigError, match="command_resampling_steps: task 'ant' draws no command"):
        make_env(events=EventsConfig(command_resampling_steps=[100, 120]))
    with pytest.raises(ConfigError, match="push_interval_steps: task 'ant' defines no push"):
        make_env(events=EventsConfig(push_interval_steps=[48, 96]))
