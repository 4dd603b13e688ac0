"""World-model training throughput: windows/s and achieved FLOP/s against this machine's fp32 matmul peak.

One training step = ``encode`` of a 32-step history (forecast step 1), ``horizon - 1`` autoregressive steps
fed back per the variant's feedback, the Gaussian NLL of every step, backward and an Adam step, on B windows for
every B of ``--batches`` and every horizon of ``--horizons`` (a cost curve from one run). FLOPs are the analytic
matmul counts of :mod:`worldmodel.model.flops` (training = 3 x forward); the peak is the best of 10 large ``torch.mm``
timed in the same run, in the row's precision (``--precisions fp32 tf32``: TF32 off, then on, for every shape; with
TF32 off the cuDNN GRU on a GPU is fp32 like the peak). Times are best-of-N steps
(robust to other load).

    python benchmarks/wm_throughput.py --quick          # ~1-2 min on 2 CPU cores
    python benchmarks/wm_throughput.py --quick --variants ensemble per_head --batches 256 1024 --horizons 1 8 32
    python benchmarks/wm_throughput.py --device cuda --variants ensemble independent mc_dropout
"""

from __future__ import annotations

import argparse
import itertools
import time

import torch
from timing import PRECISIONS, add_precisions, matmul_peak, set_precision, sync

from worldmodel.base.config import replace
from worldmodel.model.flops import training_flops
from worldmodel.model.losses import auxiliary_losses, gaussian_nll
from worldmodel.model.network import ModelConfig, WorldModel

VARIANTS = {
    "ensemble": ModelConfig(),
    "per_head": ModelConfig(feedback="per_head"),
    "independent": ModelConfig(backbone="independent"),
    "mc_dropout": ModelConfig(kind="mc_dropout", dropout=0.1),
}


def train_step(model, optimizer, states, actions, contacts, terminated, history: int, horizon: int) -> None:
    prediction, hidden = model.encode(states[:, :history], actions[:, :history])
    losses = []
    for step in range(1, horizon + 1):
        row = history + step - 1
        aux = auxiliary_losses(prediction, terminated[:, row], contacts[:, row])
        losses.append(gaussian_nll(prediction, states[:, row]) + sum(aux.values()))
        if step < horizon:
            prediction, hidden = model.step(hidden, model.feedback_state(prediction), actions[:, row])
    loss = torch.stack(losses).mean()
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def _peak(device: torch.device, precision: str, size: int) -> float:
    """The matmul peak in ``precision``."""
    set_precision(precision)
    return matmul_peak(device, size, 10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="best of 2 timed steps per row, smaller peak probe")
    parser.add_argument("--peak-size", type=int, default=0, help="size of the matmul peak probe (0: 2048 quick, 4096)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batches", type=int, nargs="+", default=[1024], help="windows per step B, one row each")
    parser.add_argument("--history", type=int, default=32)
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--variants", nargs="+", default=["ensemble"], choices=sorted(VARIANTS))
    parser.add_argument("--state-dim", type=int, default=45, help="ANYmal-D: 45 (Ant: 105)")
    parser.add_argument("--action-dim", type=int, default=12, help="ANYmal-D: 12 (Ant: 8)")
    parser.add_argument("--contact-dim", type=int, default=8, help="ANYmal-D: 8 (Ant: 0)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    add_precisions(parser)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    repeats = 2 if args.quick else 5
    peak_size = args.peak_size or (2048 if args.quick else 4096)
    peaks = {precision: _peak(device, precision, peak_size) for precision in args.precisions}
    torch.manual_seed(0)
    window, largest = args.history + max(args.horizons), max(args.batches)
    states = torch.randn(largest, window, args.state_dim, device=device)
    actions = torch.randn(largest, window, args.action_dim, device=device)
    contacts = (torch.rand(largest, window, args.contact_dim, device=device) > 0.5).float()
    terminated = torch.zeros(largest, window, dtype=torch.bool, device=device)
    peak_text = ", ".join(f"{PRECISIONS[p]} {peak / 1e9:,.1f}" for p, peak in peaks.items())
    print(f"device {device}, threads {torch.get_num_threads()}, mm peak [GFLOP/s]: {peak_text}")
    print("| precision | variant | B | history+horizon | windows/s | s/step | GFLOP/step | GFLOP/s | % of mm peak |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.variants:
        config = replace(VARIANTS[name])
        model = WorldModel(config, args.state_dim, args.action_dim, args.contact_dim, True).to(device)
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
        for batch, horizon, precision in itertools.product(args.batches, args.horizons, args.precisions):
            set_precision(precision)
            batch_tensors = (t[:batch] for t in (states, actions, contacts, terminated))
            step_args = (model, optimizer, *batch_tensors, args.history, horizon)
            train_step(*step_args)  # warm-up
            sync(device)
            seconds = float("inf")
            for _ in range(repeats):  # best of: robust to other load on a shared machine
                start = time.perf_counter()
                train_step(*step_args)
                sync(device)
                seconds = min(seconds, time.perf_counter() - start)
            flops = training_flops(model, batch, args.history, horizon)
            print(
                f"| {precision} | {name} | {batch} | {args.history}+{horizon} | {batch / seconds:,.0f} "
                f"| {seconds:.2f} | {flops / 1e9:,.0f} | {flops / seconds / 1e9:,.1f} "
                f"| {100 * flops / seconds / peaks[precision]:.0f}% |"
            )


if __name__ == "__main__":
    main()
