# The reference's imagination for ANYmal-D (RWM-U's offline policy training; Isaac Lab's flat ANYmal-D task), as
# an overlay on any ANYmal MOPO-PPO config: commands resampled every 100-120 steps inside an episode, pushes of
# +-0.5 m/s on the base's planar velocity every 48-96 steps, Isaac Lab's observation noise on the policy's input,
# 256-step episodes (mopo/imagination_events.py). Episodes already carry over between PPO iterations (rsl-rl's
# runner never resets the envs between iterations). Evaluations run the model without these events.
# RESULTS.md ("MOPO-PPO on medium ANYmal-D") measures it against its absence:
# `mopo sweep --config configs/anymal/sweep_medium.yaml --config configs/anymal/mopo_medium_budget.yaml
# --config configs/anymal/mopo_imagination_reference.yaml 'lambdas=[1.0]' sweep_dir=runs/sweep/medium_budget_reference_l1`
imagination:
  episode_length: 256
  events:
    command_resampling_steps: [100, 120]
    push_interval_steps: [48, 96]
    push_velocity: 0.5
    observation_noise: 1.0
