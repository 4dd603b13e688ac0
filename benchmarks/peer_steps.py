"""Peer world-model steps: one imagined step of N envs, our world model next to three published designs, one run.

Every row times one imagined step of N envs on the same device in the same run (best of ``--repeats`` blocks of
``--steps`` steps), counts its matmul FLOPs per env-step analytically (:mod:`worldmodel.model.flops`' convention: 2 per
multiply-accumulate, matmuls only; bias adds, activations, sampling and gathers are not counted) and gives the
FLOP/s it achieves as a fraction of the run's fp32 matmul peak. The peers are written here in plain torch from
their published code: their shapes and their batching (what decides their speed), random weights (which do not):

- **ours**: :meth:`WorldModel.step` then :meth:`WorldModel.feedback_state`, ``ModelConfig()`` with the robot's
  contact and termination outputs: a 2 x 256 GRU, 5 heads [256, 256] (ELU) as one batched matmul per layer.
  ``mean`` feeds one stream back; ``per_head`` feeds every head its own mean, E streams through the GRU
  (``configs/anymal/wm.yaml``).
- **RWM-U** (Li et al. 2025; leggedrobotics/rsl_rl_rwm ``rsl_rl/modules/system_dynamics.py``,
  ``modules/architectures/rnn.py`` and ``mlp.py``; sizes from leggedrobotics/robotic_world_model
  ``scripts/reinforcement_learning/model_based/configs/``): two 2 x 256 GRUs (a state base and an auxiliary base) on
  the same input; 5 members, each with its own one-hidden-layer [128] ReLU MLPs for the mean, the log-std, the
  contacts and the termination, applied one member at a time in a Python loop. The GRUs keep their hidden state
  between calls (the rollout feeds the 32-step history once, then one step per call), and one stream is fed back:
  the mean of a member drawn per env (a gather). Each step also computes the aleatoric and epistemic uncertainty.
- **OfflineRL-Kit** ``EnsembleDynamicsModel`` (MOPO, COMBO; yihaosun1124/OfflineRL-Kit
  ``offlinerlkit/modules/dynamics_module.py``, ``nets/ensemble_linear.py``, ``dynamics/ensemble_dynamics.py``): 7
  MLPs of 4 x 200 with swish (written as ``x * sigmoid(x)``), the input broadcast to all 7 by ``einsum``; outputs
  mean and log-variance of (delta state, reward), soft-clamped; every member is sampled, one of 5 elites is picked
  per env, and MOPO's penalty is the max over members of the std's norm. OfflineRL-Kit does the sampling and the
  penalty in NumPy after copying the (7, N, 2(D + 1)) outputs to the host; here they stay on the device, which
  favours it on a GPU.
- **mbrl-lib** ``GaussianMLP`` (PETS, MBPO; facebookresearch/mbrl-lib ``mbrl/models/gaussian_mlp.py``,
  ``models/util.py``, ``models/one_dim_tr_model.py``, ``examples/conf/dynamics_model/gaussian_mlp_ensemble.yaml``):
  7 MLPs of 4 x 200 with SiLU, each layer ``x.matmul(weight[elites])`` over the 5 elites; ``random_model`` shuffles
  the N inputs into 5 groups of N / 5 (each elite computes only its own envs) and unshuffles, ``expectation`` runs
  every elite on all N and averages; the next state is a sample of the result plus the state. mbrl-lib refuses an
  N that is not a multiple of the elites; here such an N is padded to the next multiple.

The peers have no recurrence, so an env-step costs them fewer FLOPs than ours: the table gives the FLOPs per
env-step, the absolute env-steps/s and the FLOP/s (speed per FLOP), each with the ratio of ours (``mean``) to the row.

    python benchmarks/peer_steps.py --robot anymal --threads 2          # ~1 min on 2 CPU cores
    python benchmarks/peer_steps.py --device cuda --sizes 4096 16384 65536
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from timing import best_time, matmul_peak, set_precision
from torch import Tensor, nn

from envs import make_task
from envs.tasks.task import Task
from worldmodel.model.flops import ModelFlops, gru_step_flops
from worldmodel.model.network import ModelConfig, WorldModel

PROPAGATIONS = ("random_model", "expectation")
"""mbrl-lib's ``propagation_method`` values timed here (``fixed_model`` costs what ``random_model`` does)."""


@dataclass(frozen=True)
class RwmuSizes:
    """RWM-U's ensemble, from robotic_world_model's offline configs (``ensemble_size=5``, ``rnn_num_layers=2``,
    ``rnn_hidden_size=256``, every head shape ``[128]``)."""

    members: int = 5
    gru_layers: int = 2
    gru_hidden: int = 256
    head_hidden: int = 128


@dataclass(frozen=True)
class MlpEnsembleSizes:
    """OfflineRL-Kit's and mbrl-lib's defaults (``num_ensemble=7``, ``n_elites=5``, 4 hidden layers of 200)."""

    members: int = 7
    elites: int = 5
    hidden: tuple[int, ...] = (200, 200, 200, 200)


RWMU, MLP_ENSEMBLE = RwmuSizes(), MlpEnsembleSizes()


@dataclass
class Case:
    """One timed row: a model's imagined step of N envs with its inputs bound."""

    name: str
    design: str
    flops_per_env: float
    """Analytic matmul FLOPs per env-step."""
    step: Callable[[], object]


def mlp_flops(sizes: list[int]) -> int:
    """Matmul FLOPs of one MLP of widths ``sizes`` for one input row."""
    return sum(2 * a * b for a, b in itertools.pairwise(sizes))


def soft_bound(x: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """The PETS bound of a log-variance, upper then lower, shared by all three peers."""
    x = high - F.softplus(high - x)
    return low + F.softplus(x - low)


def our_case(task: Task, feedback: str, num_envs: int, device: torch.device) -> Case:
    """Our paper model's autoregressive step in the steady state of a rollout (streams already split)."""
    config = ModelConfig(feedback=feedback)
    model = WorldModel(config, task.state_dim, task.action_dim, task.contact_dim, task.has_termination)
    model = model.to(device).eval()
    streams = model.num_members if feedback == "per_head" else 1
    hidden = model.initial_hidden(streams * num_envs, device)
    state_shape = (model.num_members, num_envs) if feedback == "per_head" else (num_envs,)
    state = torch.randn(*state_shape, task.state_dim, device=device)
    action = torch.randn(num_envs, task.action_dim, device=device)

    def step() -> Tensor:
        prediction, _ = model.step(hidden, state, action)
        return model.feedback_state(prediction)

    heads = f"{model.num_members} heads {config.head_hidden}"
    design = f"GRU {config.num_layers}x{config.hidden_size}, {heads} batched; {streams} stream{'s' * (streams > 1)}"
    return Case(f"ours ({feedback})", design, ModelFlops.of(model).step(), step)


class RwmuEnsemble(nn.Module):
    """RWM-U's ``SystemDynamicsEnsemble`` with its GRU bases (module docstring), for one imagined step.

    Args:
        task: Gives D, A and C (the contact head is left out when C = 0, as RWM-U does).
    """

    def __init__(self, task: Task) -> None:
        super().__init__()
        members, hidden, layers, width = RWMU.members, RWMU.gru_hidden, RWMU.gru_layers, RWMU.head_hidden
        inputs, d = task.state_dim + task.action_dim, task.state_dim
        self.state_base = nn.GRU(inputs, hidden, layers, batch_first=True)
        self.auxiliary_base = nn.GRU(inputs, hidden, layers, batch_first=True)

        def heads(outputs: int) -> nn.ModuleList:
            return nn.ModuleList(
                nn.Sequential(nn.Linear(hidden, width), nn.ReLU(), nn.Linear(width, outputs)) for _ in range(members)
            )

        self.mean_heads, self.log_std_heads = heads(d), heads(d)
        self.contact_heads = heads(task.contact_dim) if task.contact_dim else nn.ModuleList()
        self.termination_heads = heads(1)
        self.min_log_std = nn.Parameter(torch.full((members, 1, d), -5.0))
        self.log_delta_log_std = nn.Parameter(torch.zeros(members, 1, d))

    def step(
        self, hidden: tuple[Tensor, Tensor], state: Tensor, action: Tensor, member: Tensor
    ) -> tuple[Tensor, Tensor | None, Tensor, Tensor, Tensor, tuple[Tensor, Tensor]]:
        """One imagined step of N envs.

        Args:
            hidden: The state and auxiliary bases' hidden states, each (layers, N, H).
            state: Normalized state (N, D).
            action: Normalized action (N, A).
            member: The member drawn for each env (1, N, 1) int64.

        Returns:
            The fed-back state (N, D); the drawn member's contact logits (N, C) (None without contacts) and
            termination logit (N, 1); the aleatoric and epistemic uncertainty (N,); the new hidden states.
        """
        x = torch.cat([state, action], dim=-1).unsqueeze(1)
        state_features, state_hidden = self.state_base(x, hidden[0])
        auxiliary_features, auxiliary_hidden = self.auxiliary_base(x, hidden[1])
        state_features, auxiliary_features = state_features[:, -1], auxiliary_features[:, -1]
        means, stds, contacts, terminations = [], [], [], []
        for e, (mean_head, log_std_head) in enumerate(zip(self.mean_heads, self.log_std_heads, strict=True)):
            low = self.min_log_std[e]
            log_std = soft_bound(log_std_head(state_features), low, low + self.log_delta_log_std[e].exp())
            means.append((mean_head(state_features) + state).unsqueeze(0))
            stds.append(log_std.exp().unsqueeze(0))
        for contact_head in self.contact_heads:
            contacts.append(contact_head(auxiliary_features).unsqueeze(0))
        for termination_head in self.termination_heads:
            terminations.append(termination_head(auxiliary_features).unsqueeze(0))
        means, stds, terminations = torch.cat(means), torch.cat(stds), torch.cat(terminations)
        fed = torch.gather(means, 0, member.repeat(1, 1, means.shape[-1])).squeeze(0)
        termination = torch.gather(terminations, 0, member).squeeze(0)
        contact = None
        if contacts:
            contacts = torch.cat(contacts)
            contact = torch.gather(contacts, 0, member.repeat(1, 1, contacts.shape[-1])).squeeze(0)
        aleatoric, epistemic = stds.mean(dim=0).sum(dim=1), means.std(dim=0).sum(dim=1)
        return fed, contact, termination, aleatoric, epistemic, (state_hidden, auxiliary_hidden)

    @staticmethod
    def flops_per_env(task: Task) -> int:
        """Matmul FLOPs of one step per env: both GRUs and every member's MLPs."""
        gru = 2 * gru_step_flops(task.state_dim + task.action_dim, RWMU.gru_hidden, RWMU.gru_layers)
        outputs = [task.state_dim, task.state_dim, 1] + ([task.contact_dim] if task.contact_dim else [])
        return gru + RWMU.members * sum(mlp_flops([RWMU.gru_hidden, RWMU.head_hidden, out]) for out in outputs)


def rwmu_case(task: Task, num_envs: int, device: torch.device, generator: torch.Generator) -> Case:
    model = RwmuEnsemble(task).to(device).eval()
    hidden = tuple(torch.zeros(RWMU.gru_layers, num_envs, RWMU.gru_hidden, device=device) for _ in range(2))
    state = torch.randn(num_envs, task.state_dim, device=device)
    action = torch.randn(num_envs, task.action_dim, device=device)
    member = torch.randint(RWMU.members, (1, num_envs, 1), device=device, generator=generator)
    mlps = f"{RWMU.members} x {3 + bool(task.contact_dim)} MLPs [{RWMU.head_hidden}]"
    design = f"2 GRUs {RWMU.gru_layers}x{RWMU.gru_hidden}, {mlps} in a loop; 1 stream, hidden kept"
    return Case("RWM-U", design, model.flops_per_env(task), lambda: model.step(hidden, state, action, member))


class EnsembleMLP(nn.Module):
    """E MLPs stored as (E, in, out) weights and (E, 1, out) biases, the layout of OfflineRL-Kit's ``EnsembleLinear``
    and of mbrl-lib's ``EnsembleLinearLayer``.

    Args:
        members: E.
        sizes: Widths [in, hidden..., out].
    """

    def __init__(self, members: int, sizes: list[int]) -> None:
        super().__init__()
        pairs = list(itertools.pairwise(sizes))
        self.weights = nn.ParameterList(nn.Parameter(torch.randn(members, a, b) / math.sqrt(a)) for a, b in pairs)
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(members, 1, b)) for _, b in pairs)

    def einsum_forward(self, x: Tensor) -> Tensor:
        """OfflineRL-Kit's: x (B, in) broadcast to every member by ``einsum``, swish between layers -> (E, B, out)."""
        last = len(self.weights) - 1
        for index, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.einsum("ij,bjk->bik" if x.dim() == 2 else "bij,bjk->bik", x, weight) + bias
            if index < last:
                x = x * torch.sigmoid(x)
        return x

    def matmul_forward(self, x: Tensor, members: list[int]) -> Tensor:
        """mbrl-lib's: x (M or 1, B, in) ``matmul`` the ``members``' weights (M, in, out), SiLU -> (M, B, out)."""
        last = len(self.weights) - 1
        for index, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x.matmul(weight[members]) + bias[members]
            if index < last:
                x = F.silu(x)
        return x


def _mlp_ensemble(task: Task, device: torch.device) -> tuple[EnsembleMLP, list[int], Tensor, Tensor]:
    """The 7-member MLP ensemble predicting (delta state, reward), with its log-variance bounds (-10, 0.5)."""
    sizes = [task.state_dim + task.action_dim, *MLP_ENSEMBLE.hidden, 2 * (task.state_dim + 1)]
    model = EnsembleMLP(MLP_ENSEMBLE.members, sizes).to(device)
    low = torch.full((task.state_dim + 1,), -10.0, device=device)
    return model, sizes, low, torch.full_like(low, 0.5)


def offlinerl_kit_case(task: Task, num_envs: int, device: torch.device, generator: torch.Generator) -> Case:
    model, sizes, low, high = _mlp_ensemble(task, device)
    state = torch.randn(num_envs, task.state_dim, device=device)
    action = torch.randn(num_envs, task.action_dim, device=device)
    shift, scale = torch.zeros(sizes[0], device=device), torch.ones(sizes[0], device=device)
    elites, rows = torch.arange(MLP_ENSEMBLE.elites, device=device), torch.arange(num_envs, device=device)

    def step() -> tuple[Tensor, Tensor]:
        mean, log_var = model.einsum_forward((torch.cat([state, action], dim=-1) - shift) / scale).chunk(2, dim=-1)
        log_var = soft_bound(log_var, low, high)
        mean[..., :-1] += state
        std = log_var.exp().sqrt()
        samples = mean + torch.randn(mean.shape, device=device, generator=generator) * std
        pick = elites[torch.randint(len(elites), (num_envs,), device=device, generator=generator)]
        chosen = samples[pick, rows]
        penalty = torch.linalg.vector_norm(std, dim=2).amax(dim=0)
        return chosen[:, :-1], chosen[:, -1] - penalty

    design = "7 MLPs 4x200 swish, einsum over all 7; 1 of 5 elites per env"
    return Case("OfflineRL-Kit", design, MLP_ENSEMBLE.members * mlp_flops(sizes), step)


def mbrl_lib_case(
    task: Task, propagation: str, num_envs: int, device: torch.device, generator: torch.Generator
) -> Case:
    model, sizes, low, high = _mlp_ensemble(task, device)
    elites = list(range(MLP_ENSEMBLE.elites))
    padded = -(-num_envs // len(elites)) * len(elites)
    state = torch.randn(num_envs, task.state_dim, device=device)
    action = torch.randn(num_envs, task.action_dim, device=device)
    shift, scale = torch.zeros(sizes[0], device=device), torch.ones(sizes[0], device=device)
    width = task.state_dim + 1

    def random_model(x: Tensor) -> tuple[Tensor, Tensor]:
        rows = torch.cat([x, x[: padded - num_envs]]) if padded > num_envs else x
        order = torch.randperm(padded, device=device, generator=generator)
        out = model.matmul_forward(rows[order].view(len(elites), padded // len(elites), -1), elites)
        mean = out[..., :width].reshape(padded, width)
        log_var = soft_bound(out[..., width:], low, high).reshape(padded, width)
        mean[order], log_var[order] = mean.clone(), log_var.clone()
        return mean[:num_envs], log_var[:num_envs]

    def expectation(x: Tensor) -> tuple[Tensor, Tensor]:
        out = model.matmul_forward(x.unsqueeze(0), elites)
        return out[..., :width].mean(dim=0), soft_bound(out[..., width:], low, high).mean(dim=0)

    forward = random_model if propagation == "random_model" else expectation

    def step() -> tuple[Tensor, Tensor]:
        mean, log_var = forward((torch.cat([state, action], dim=-1) - shift) / scale)
        sample = torch.normal(mean, log_var.exp().sqrt(), generator=generator)
        return sample[:, :-1] + state, sample[:, -1]

    if propagation == "random_model":
        design, flops = "7 MLPs 4x200 SiLU; 5 elites, N/5 envs each", padded / num_envs * mlp_flops(sizes)
    else:
        design, flops = "7 MLPs 4x200 SiLU; 5 elites on all N, mean", len(elites) * mlp_flops(sizes)
    return Case(f"mbrl-lib ({propagation})", design, flops, step)


def cases(task: Task, num_envs: int, device: torch.device) -> list[Case]:
    """The rows of one N, ours first (the ratios are to ``ours (mean)``)."""
    generator = torch.Generator(device=device).manual_seed(0)
    torch.manual_seed(0)
    rows = [our_case(task, feedback, num_envs, device) for feedback in ("mean", "per_head")]
    rows += [rwmu_case(task, num_envs, device, generator), offlinerl_kit_case(task, num_envs, device, generator)]
    rows += [mbrl_lib_case(task, propagation, num_envs, device, generator) for propagation in PROPAGATIONS]
    return rows


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    robots = "anymal: ANYmal-D, D=45 A=12 C=8; ant: Ant-v5, D=105 A=8 C=0"
    parser.add_argument("--robot", choices=("anymal", "ant"), default="anymal", help=robots)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096, 16384], help="numbers of envs N")
    parser.add_argument("--steps", type=int, default=10, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks (the best is reported)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    parser.add_argument("--peak-size", type=int, default=0, help="matmul peak probe size (0: 2048 CPU, 8192 CUDA)")
    args = parser.parse_args()
    if min(args.sizes) < 1 or args.steps < 1 or args.repeats < 1:
        parser.error(f"--sizes, --steps and --repeats must be >= 1, got {args.sizes}, {args.steps}, {args.repeats}")
    return args


def main() -> None:
    args = parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    precision = set_precision()
    task = make_task(args.robot)
    peak_size = args.peak_size or (8192 if device.type == "cuda" else 2048)
    peak = matmul_peak(device, peak_size, max(3, args.repeats))
    scale, unit = (1e12, "TFLOP/s") if device.type == "cuda" else (1e9, "GFLOP/s")
    print(
        f"device {device}, torch threads {torch.get_num_threads()}, {precision}, matmul peak {peak / scale:.2f} {unit} "
        f"({peak_size}^2); {args.robot}: D={task.state_dim} A={task.action_dim} C={task.contact_dim}; "
        f"best of {args.repeats} x {args.steps} steps"
    )
    print()
    ratios = f"ours/row steps/s | ours/row {unit}"
    print(f"| N | model | design | MFLOP/env-step | env-steps/s | {unit} | % of peak | {ratios} |")
    print("|---|---|---|---|---|---|---|---|---|")
    for num_envs in args.sizes:
        measured = []
        for case in cases(task, num_envs, device):
            with torch.no_grad():
                best_time(case.step, device, 3, 1)  # warm-up: allocator, kernel selection
                measured.append((case, best_time(case.step, device, args.steps, args.repeats)))
        ours, ours_seconds = measured[0]
        ours_rate = ours.flops_per_env * num_envs / ours_seconds
        for case, seconds in measured:
            rate = case.flops_per_env * num_envs / seconds
            print(
                f"| {num_envs} | {case.name} | {case.design} | {case.flops_per_env / 1e6:.3f} "
                f"| {num_envs / seconds:,.0f} | {rate / scale:,.2f} | {rate / peak:.0%} "
                f"| {seconds / ours_seconds:.2f} | {ours_rate / rate:.2f} |"
            )


if __name__ == "__main__":
    main()
