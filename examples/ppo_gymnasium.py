"""Continuous-action PPO for any gymnasium 1.x vector env, in one file (CleanRL-style).

    python examples/ppo_gymnasium.py --env Pendulum-v1 --num-envs 4 --total-timesteps 200000
    python examples/ppo_gymnasium.py --env imagination --world-model runs/wm/ant --num-envs 64

Only :func:`make_env` knows what the environment is: a gymnasium id (``gymnasium.make_vec``) or the imagination
of a trained world model (:class:`mopo.imagination.gym_adapter.ImaginationVectorEnv`). The training loop reads
``envs.metadata["autoreset_mode"]`` (https://farama.org/Vector-Autoreset-Mode) and handles each mode:

- ``NEXT_STEP``: the step after an episode end only resets its env (its action is ignored, its reward is 0);
  that step is left out of the losses, and the terminal observation returned at the end is bootstrapped.
- ``SAME_STEP``: the terminal observation of a finished env is ``infos["final_obs"]``; it is bootstrapped.
- ``DISABLED``: the loop bootstraps the returned terminal observations and restarts the finished envs with
  ``reset(options={"reset_mask": ended})``.

Time-outs (truncations) bootstrap ``V(terminal observation)``; terminations do not. Episode statistics (of the
raw rewards) come from gymnasium's vector ``RecordEpisodeStatistics``; rewards are scaled by its ``NormalizeReward``
(which handles every mode); observations are z-scored by running statistics in the loop (gymnasium's vector
``NormalizeObservation`` accepts only ``NEXT_STEP``).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import time
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.wrappers.vector import NormalizeReward, RecordEpisodeStatistics
from torch import Tensor, nn


@dataclass
class Args:
    """Command-line arguments (``--num-envs 4`` sets ``num_envs``)."""

    env: str = "Pendulum-v1"
    """A gymnasium id for ``gymnasium.make_vec``, or ``imagination`` for the world model of ``--world-model``."""
    world_model: str = ""
    """World-model run folder (or checkpoint file) for ``--env imagination``."""
    autoreset_mode: str = "NextStep"
    """The vector env's autoreset mode: ``NextStep``, ``SameStep`` or ``Disabled``."""
    num_envs: int = 4
    """N, environments stepped in parallel."""
    total_timesteps: int = 100_000
    """Environment steps over all envs; rounded down to whole rollouts."""
    num_steps: int = 256
    """T, steps per env in one rollout."""
    learning_rate: float = 3e-4
    """Adam learning rate, annealed linearly to 0."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """lambda of generalized advantage estimation."""
    update_epochs: int = 10
    """Passes over each rollout."""
    num_minibatches: int = 32
    """Minibatches per pass."""
    clip_coef: float = 0.2
    """PPO's ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    vf_coef: float = 0.5
    """Value loss weight."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    hidden: int = 64
    """Width of the two hidden layers of the actor and of the critic."""
    seed: int = 1
    """Seeds torch, the env reset and the action space."""
    device: str = "cpu"
    """Torch device of the policy (and of the world model for ``--env imagination``)."""
    horizon: int = 160
    """``--env imagination``: time-out of an imagined episode, in steps."""
    history: int = 32
    """``--env imagination``: rows of the real start history."""
    penalty_lambda: float = 1.0
    """``--env imagination``: lambda of the uncertainty-penalized reward ``r - lambda * u``."""


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of the dataclass ``cls`` (for ``--help``)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for node, after in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
            docs[node.target.id] = after.value.value
    return docs


def parse_args(argv: list[str] | None = None) -> Args:
    """:class:`Args` from the command line (``argv``; None reads ``sys.argv``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    docs = field_docs(Args)
    for field in dataclasses.fields(Args):
        parser.add_argument(
            f"--{field.name.replace('_', '-')}", type=type(field.default), default=field.default, help=docs[field.name]
        )
    return Args(**vars(parser.parse_args(argv)))


def make_env(args: Args) -> VectorEnv:
    """The vector env to train on: the only place that knows what it is."""
    mode = AutoresetMode(args.autoreset_mode)
    if args.env == "imagination":
        from mopo.imagination.config import ImaginationConfig
        from mopo.imagination.factory import make_imagination_env
        from mopo.imagination.gym_adapter import ImaginationVectorEnv
        from worldmodel.run.checkpoint import load_world_model

        if not args.world_model:
            raise SystemExit("--env imagination needs --world-model <run_dir> (a folder written by mopo train-wm)")
        config = ImaginationConfig(
            num_envs=args.num_envs,
            episode_length=args.horizon,
            history=args.history,
            penalty_lambda=args.penalty_lambda,
            seed=args.seed,
            device=args.device,
        )
        world_model = load_world_model(args.world_model, args.device)
        return ImaginationVectorEnv(make_imagination_env(config, world_model), mode)
    vector_kwargs = {"autoreset_mode": mode}
    return gymnasium.make_vec(args.env, args.num_envs, vectorization_mode="sync", vector_kwargs=vector_kwargs)


def layer(inputs: int, outputs: int, gain: float = float(np.sqrt(2))) -> nn.Linear:
    """A linear layer with orthogonal weights and zero bias (PPO's usual initialization)."""
    linear = nn.Linear(inputs, outputs)
    nn.init.orthogonal_(linear.weight, gain)
    nn.init.zeros_(linear.bias)
    return linear


class Agent(nn.Module):
    """A Gaussian actor with a state-independent log std and a critic, each an MLP of two tanh layers."""

    def __init__(self, observation_dim: int, action_dim: int, hidden: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(
            layer(observation_dim, hidden), nn.Tanh(), layer(hidden, hidden), nn.Tanh(), layer(hidden, 1, 1.0)
        )
        self.actor_mean = nn.Sequential(
            layer(observation_dim, hidden), nn.Tanh(), layer(hidden, hidden), nn.Tanh(), layer(hidden, action_dim, 0.01)
        )
        self.actor_log_std = nn.Parameter(torch.zeros(action_dim))

    def value(self, obs: Tensor) -> Tensor:
        """(B, O) -> (B,)."""
        return self.critic(obs).squeeze(-1)

    def act(self, obs: Tensor, action: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(B, O) -> action (B, A) (sampled unless given), its log-probability, the entropy and the value (B,)."""
        mean = self.actor_mean(obs)
        distribution = torch.distributions.Normal(mean, self.actor_log_std.exp().expand_as(mean))
        if action is None:
            action = distribution.sample()
        log_prob = distribution.log_prob(action).sum(-1)
        return action, log_prob, distribution.entropy().sum(-1), self.value(obs)


class RunningNormalizer:
    """Clipped z-scores of observations by their running mean and variance (parallel update of Chan et al.)."""

    def __init__(self, dim: int, device: torch.device, clip: float = 10.0) -> None:
        self.mean = torch.zeros(dim, device=device)
        self.var = torch.ones(dim, device=device)
        self.count = 1e-4  # a tiny prior count keeps the first update finite
        self.clip = clip

    def update(self, batch: Tensor) -> None:
        """Adds a batch (B, O) to the statistics."""
        batch_mean, batch_var, n = batch.mean(0), batch.var(0, unbiased=False), len(batch)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def __call__(self, obs: Tensor) -> Tensor:
        """(B, O) -> (B, O)."""
        return ((obs - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-self.clip, self.clip)


def advantages(
    rewards: Tensor, values: Tensor, next_values: Tensor, terminated: Tensor, ended: Tensor, gamma: float, lam: float
) -> Tensor:
    """Generalized advantage estimates (T, N) of a rollout.

    Args:
        rewards: Reward of each step. Shape: (T, N).
        values: V of each step's observation. Shape: (T, N).
        next_values: V of each step's next observation (the terminal one where the episode ended). Shape: (T, N).
        terminated: The episode terminated at the step (no bootstrap). Shape: (T, N) bool.
        ended: The episode terminated or was truncated at the step (the trace stops). Shape: (T, N) bool.
    """
    deltas = rewards + gamma * next_values * (~terminated) - values
    result = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in reversed(range(len(rewards))):
        running = deltas[t] + gamma * lam * (~ended[t]) * running
        result[t] = running
    return result


def check_spaces(envs: VectorEnv) -> tuple[int, int]:
    """(O, A) of a vector env with flat Box observations and actions."""
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    if not (isinstance(obs_space, spaces.Box) and isinstance(action_space, spaces.Box)):
        raise SystemExit(f"ppo_gymnasium needs Box observations and actions, got {obs_space} and {action_space}")
    if len(obs_space.shape) != 1 or len(action_space.shape) != 1:
        raise SystemExit(f"ppo_gymnasium needs flat (1-d) spaces, got {obs_space.shape} and {action_space.shape}")
    return obs_space.shape[0], action_space.shape[0]


def terminal_observations(
    envs: VectorEnv, mode: AutoresetMode, next_obs: np.ndarray, ended: np.ndarray, infos: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a step's terminal observation is not its next observation, per autoreset mode.

    Returns:
        mask (N,) bool of those envs, their terminal observations (K, O), and the observations (N, O) to continue
        from (DISABLED: the finished envs restarted here).
    """
    if mode == AutoresetMode.SAME_STEP and "final_obs" in infos:
        mask = infos["_final_obs"]
        return mask, np.stack(infos["final_obs"][mask]), next_obs
    if mode == AutoresetMode.DISABLED and ended.any():
        terminal = next_obs[ended]
        next_obs, _ = envs.reset(options={"reset_mask": ended})
        return ended, terminal, next_obs
    return np.zeros(len(ended), dtype=bool), next_obs[:0], next_obs  # NEXT_STEP: the next obs is the terminal one


class Collector:
    """Steps a vector env with the agent and fills the rollout buffers, across rollouts (module docstring).

    Args:
        envs: Any gymnasium 1.x vector env with flat Box spaces.
        agent: The policy and value function.
        device: Where the agent and the buffers live.
        seed: Seeds the env reset and the action space.
    """

    def __init__(self, envs: VectorEnv, agent: Agent, device: torch.device, seed: int) -> None:
        self.envs, self.agent, self.device = envs, agent, device
        self.mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.low, self.high = (
            self.tensor(bound) for bound in (envs.single_action_space.low, envs.single_action_space.high)
        )
        self.normalizer = RunningNormalizer(envs.single_observation_space.shape[0], device)
        obs, _ = envs.reset(seed=seed)
        envs.action_space.seed(seed)
        self.obs = self.observe(obs)
        self.restarting = np.zeros(envs.num_envs, dtype=bool)  # NEXT_STEP: envs whose next step only resets
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []
        self.skipped_steps = 0

    def tensor(self, array: np.ndarray) -> Tensor:
        return torch.as_tensor(np.asarray(array), dtype=torch.float32, device=self.device)

    def observe(self, array: np.ndarray) -> Tensor:
        """Raw observations (B, O) -> the policy's input, after adding them to the running statistics."""
        raw = self.tensor(array)
        self.normalizer.update(raw)
        return self.normalizer(raw)

    @torch.no_grad()
    def rollout(self, num_steps: int) -> dict[str, Tensor]:
        """``num_steps`` steps of every env: buffers (T, N, ...) with ``next_values`` V of each step's terminal or
        next observation and ``valid`` False on NEXT_STEP's reset-only steps."""
        names = ("obs", "actions", "log_probs", "rewards", "values", "terminated", "ended", "valid")
        steps: dict[str, list[Tensor]] = {name: [] for name in names}
        final_values = torch.full((num_steps, self.envs.num_envs), torch.nan, device=self.device)
        for step in range(num_steps):
            action, log_prob, _, value = self.agent.act(self.obs)
            clipped = torch.clamp(action, self.low, self.high).cpu().numpy()
            next_obs, reward, terminated, truncated, infos = self.envs.step(clipped)
            ended = np.logical_or(terminated, truncated)
            row = dict(obs=self.obs, actions=action, log_probs=log_prob, rewards=self.tensor(reward), values=value)
            row.update(terminated=terminated, ended=ended, valid=~self.restarting)
            for name, item in row.items():
                steps[name].append(torch.as_tensor(item, device=self.device))
            self.skipped_steps += int(self.restarting.sum())
            mask, terminal, next_obs = terminal_observations(self.envs, self.mode, next_obs, ended, infos)
            if mask.any():
                final_values[step, torch.as_tensor(mask, device=self.device)] = self.agent.value(
                    self.normalizer(self.tensor(terminal))
                )
            if "episode" in infos:
                done = infos["_episode"]
                self.episode_returns += infos["episode"]["r"][done].tolist()
                self.episode_lengths += infos["episode"]["l"][done].tolist()
            if self.mode == AutoresetMode.NEXT_STEP:
                self.restarting = ended
            self.obs = self.observe(next_obs)
        buffers = {name: torch.stack(items) for name, items in steps.items()}
        next_values = torch.cat([buffers["values"][1:], self.agent.value(self.obs).unsqueeze(0)])
        buffers["next_values"] = torch.where(final_values.isnan(), next_values, final_values)
        return buffers


def train(args: Args, log: Any = None) -> dict[str, Any]:
    """Trains PPO on ``make_env(args)``; ``log(update: dict)`` gets each update's diagnostics.

    Returns:
        ``updates`` (each update's losses and diagnostics), ``episode_returns``, ``episode_lengths`` and
        ``skipped_steps`` (NEXT_STEP reset steps left out of the losses).
    """
    torch.manual_seed(args.seed)
    device = torch.device(args.device)
    envs = NormalizeReward(RecordEpisodeStatistics(make_env(args)), gamma=args.gamma)
    agent = Agent(*check_spaces(envs), args.hidden).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    collector = Collector(envs, agent, device, args.seed)
    updates = []
    num_updates = args.total_timesteps // (args.num_steps * args.num_envs)
    for update in range(num_updates):
        optimizer.param_groups[0]["lr"] = args.learning_rate * (1.0 - update / num_updates)
        start = time.perf_counter()
        result = ppo_update(agent, optimizer, collector.rollout(args.num_steps), args)
        result.update(update=update, seconds=time.perf_counter() - start, episodes=len(collector.episode_returns))
        updates.append(result)
        if log is not None:
            log(result)
    envs.close()
    return {
        "updates": updates,
        "episode_returns": collector.episode_returns,
        "episode_lengths": collector.episode_lengths,
        "skipped_steps": collector.skipped_steps,
    }


def ppo_update(agent: Agent, optimizer: torch.optim.Optimizer, buffers: dict[str, Tensor], args: Args) -> dict:
    """``update_epochs`` passes of clipped PPO over the valid steps of a rollout; returns the last pass's means."""
    gae = advantages(
        buffers["rewards"],
        buffers["values"],
        buffers["next_values"],
        buffers["terminated"],
        buffers["ended"],
        args.gamma,
        args.gae_lambda,
    )
    valid = buffers["valid"].reshape(-1)
    flat = {name: value.reshape(-1, *value.shape[2:])[valid] for name, value in buffers.items() if name != "valid"}
    flat["advantages"], flat["returns"] = gae.reshape(-1)[valid], (gae + buffers["values"]).reshape(-1)[valid]
    count = len(flat["returns"])
    history: dict[str, list[float]] = {}
    for _ in range(args.update_epochs):
        for batch in torch.randperm(count, device=valid.device).chunk(args.num_minibatches):
            _, log_prob, entropy, value = agent.act(flat["obs"][batch], flat["actions"][batch])
            log_ratio = log_prob - flat["log_probs"][batch]
            ratio = log_ratio.exp()
            advantage = flat["advantages"][batch]
            advantage = (advantage - advantage.mean()) / (advantage.std(unbiased=False) + 1e-8)
            clipped = ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
            policy_loss = torch.max(-advantage * ratio, -advantage * clipped)
            losses = {
                "policy_loss": policy_loss.mean(),
                "value_loss": 0.5 * ((value - flat["returns"][batch]) ** 2).mean(),
                "entropy": entropy.mean(),
            }
            loss = losses["policy_loss"] + args.vf_coef * losses["value_loss"] - args.ent_coef * losses["entropy"]
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                losses["approx_kl"] = ((ratio - 1) - log_ratio).mean()
                losses["clipfrac"] = ((ratio - 1).abs() > args.clip_coef).float().mean()
            for name, value_ in losses.items():
                history.setdefault(name, []).append(float(value_.detach()))
    returns, values = flat["returns"], flat["values"]
    explained = 1 - torch.var(returns - values) / torch.var(returns)
    result = {name: float(np.mean(values_[-args.num_minibatches :])) for name, values_ in history.items()}
    result.update(explained_variance=float(explained), steps=count)
    return result


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)

    def log(update: dict) -> None:
        print(
            f"update {update['update']:4d}  episodes {update['episodes']:5d}  policy {update['policy_loss']:+.4f}  "
            f"value {update['value_loss']:.4f}  kl {update['approx_kl']:.4f}  clipfrac {update['clipfrac']:.3f}  "
            f"explained var {update['explained_variance']:+.3f}  {update['seconds']:.1f}s"
        )

    summary = train(args, log)
    if summary["episode_returns"]:
        print(f"last 20 episode returns: mean {np.mean(summary['episode_returns'][-20:]):.2f}")


if __name__ == "__main__":
    main()
