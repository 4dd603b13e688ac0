"""Training a world model: the trainer (``trainer``), one minibatch's rollout and loss (``minibatch``), the tally
of steps and FLOPs (``tally``), divergence checks (``divergence``), torch DDP (``distributed``) and anchor@k
calibration over several warm-ups (``calibrate``).

The top floor: may import every other room.
"""
