"""How the pipeline's diagnostics read a pair of policies: from differences paired by seed, never from means alone."""

from __future__ import annotations

from mopo.diagnostics.section import SIDES, reading
from mopo.evaluation.paired_stats import paired_difference


def differences(offline: dict[str, list[float]], behaviour: dict[str, list[float]]) -> dict:
    return {key: paired_difference(dict(enumerate(offline[key])), dict(enumerate(behaviour[key]))) for key in SIDES}


def test_model_optimizer_and_one_seed() -> None:
    behaviour = {"imagined_return": [2.5, 2.1, 2.3], "imagined_penalized_return": [1.9, 1.5, 1.6]}
    behaviour["simulated_return"] = [2.6, 2.0, 2.3]
    exploited = {"imagined_return": [2.4, 2.2, 2.2], "imagined_penalized_return": [1.8, 1.6, 1.5]}
    exploited["simulated_return"] = [-0.7, -0.8, -0.5]  # the model likes it as much, the simulator does not
    assert reading(differences(exploited, behaviour)) == "model"
    stuck = {"imagined_return": [1.3, 1.2, 1.3], "imagined_penalized_return": [0.8, 0.7, 0.4]}
    stuck["simulated_return"] = [2.5, 2.1, 2.2]  # no worse in the simulator, far worse on its own objective
    assert reading(differences(stuck, behaviour)) == "optimizer"
    noisy = {
        key: [value + (1.0 if i % 2 else -1.0) for i, value in enumerate(values)] for key, values in behaviour.items()
    }
    assert reading(differences(noisy, behaviour)) == "—"  # every interval holds 0: nothing measurable
    one = {key: values[:1] for key, values in exploited.items()}
    assert reading(differences(one, {key: values[:1] for key, values in behaviour.items()})) == "one seed: no reading"
