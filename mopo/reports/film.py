"""Qualitative open-loop rollout as robot pose: the film strip of the paper's Appendix B ("Qualitative Rollouts").

``mopo film world_model=runs/wm/anymal_adaptive_quick out=runs/film/adaptive.png`` takes one held-out
(validation) span of ``history + max(horizons)`` rows, warms the world model on its first ``history`` rows and
rolls it out open-loop on the data actions (:func:`worldmodel.truncation.rollout.autoregressive_rollout`, the same
rollout as training and ``mopo eval-wm``). Frame ``h`` shows the prediction of the state ``h`` steps after the last
history row (``h = 0`` is that row itself) as a robot pose, posed by the task (``Task.render_pose``; for a task that
cannot be posed ``mopo film`` says so in one line). ANYmal-D (:meth:`~envs.tasks.anymal.AnymalTask.render_pose`):

- joints at the predicted angles (``DEFAULT_JOINT_POS`` + the ``joint_pos`` slice);
- base roll and pitch recovered from the predicted projected gravity; yaw is not identifiable from it and not in
  the state, so it is zero;
- the base at a common origin (x = y = 0) and at the height where the ground truth's lowest foot touches the floor,
  for both robots, so any visible deviation is joint and tilt error, not translation or heading.

The ground truth is a translucent light-grey ghost (a second copy of the robot in the same scene, alpha 0.3, no
collisions); the prediction is blue. Under each frame: ``h`` and the RMSE over the 12 joint angles in radians.
The strip is a PNG (matplotlib's object API); ``video=true`` also writes every step as a GIF (imageio).

Rendering is offscreen by MuJoCo (``mujoco.Renderer``). Without a display and without an explicit ``MUJOCO_GL``,
this module selects OSMesa (``MUJOCO_GL=osmesa``, ``PYOPENGL_PLATFORM=osmesa``) before MuJoCo is imported, which
needs the system's OSMesa library (Debian/Ubuntu: ``apt-get install libosmesa6``); ``MUJOCO_GL=egl`` uses a GPU's
EGL instead. MuJoCo picks its GL backend when it is first imported, so in a process that imported it earlier
set ``MUJOCO_GL`` in the environment beforehand (:func:`offscreen_rendering_available` probes in a subprocess).
"""

from __future__ import annotations

import os
import subprocess
import sys


def configure_offscreen_gl() -> None:
    """Selects OSMesa for MuJoCo when there is no display and no explicit ``MUJOCO_GL`` (before mujoco is imported)."""
    if not os.environ.get("DISPLAY") and not os.environ.get("MUJOCO_GL"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


configure_offscreen_gl()

from dataclasses import dataclass  # noqa: E402  (the GL choice above must precede the mujoco import)
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from envs.tasks.task import Task, make_task  # noqa: E402
from mopo.imagination.data import ImaginationData, load_imagination_data  # noqa: E402
from worldmodel.base.config import to_dict  # noqa: E402
from worldmodel.base.errors import ConfigError  # noqa: E402
from worldmodel.base.io import atomic_write, atomic_write_json, provenance, resolve_device  # noqa: E402
from worldmodel.base.ranges import bounded, check_ranges  # noqa: E402
from worldmodel.data.windows import Batch  # noqa: E402
from worldmodel.evaluation.evaluate import point_prediction  # noqa: E402
from worldmodel.run.checkpoint import load_world_model  # noqa: E402
from worldmodel.truncation.rollout import autoregressive_rollout  # noqa: E402

LABEL_HEIGHT = 48
"""Pixels under each frame for its caption (horizon and joint RMSE)."""
PREDICTION_RGBA = (0.2, 0.4, 0.9, 1.0)
GHOST_RGBA = (0.9, 0.9, 0.9, 0.3)
GHOST_PREFIX = "ghost_"


@dataclass
class FilmConfig:
    """``mopo film world_model=<run or checkpoint.pt> [out=film.png] [horizons=[0,8,32,96,160]] ...``."""

    world_model: str = ""
    """World-model run folder or ``checkpoint.pt`` (an ANYmal-D model); required."""
    data_path: str = ""
    """The dataset folder, when it moved since world-model training; empty uses the recorded one."""
    out: str = ""
    """PNG strip; empty writes ``film.png`` in the world model's run folder. A JSON of the numbers goes beside it."""
    horizons: list[int] = bounded([0, 8, 32, 96, 160], low=0, nonempty=True)
    """Forecast steps shown, in order (0 = the last history row); the span needs ``history + max`` rows."""
    history: int = bounded(32, low=1)
    """Teacher-forced rows before the open-loop rollout (the paper's 32)."""
    seed: int = bounded(0, low=0)
    """Picks the validation span among those long enough."""
    width: int = bounded(320, low=1)
    """Pixels per frame, horizontally."""
    height: int = bounded(240, low=1)
    """Pixels per frame, vertically (the caption adds :data:`LABEL_HEIGHT`)."""
    camera_distance: float = bounded(2.6, low=0, open_low=True)
    """Free camera distance from the base (m)."""
    camera_azimuth: float = bounded(135.0)
    """Free camera azimuth (degrees)."""
    camera_elevation: float = bounded(-15.0, -90, 90)
    """Free camera elevation (degrees)."""
    video: bool = False
    """Also write every step 0 .. max(horizons) as a GIF beside the PNG."""
    fps: int = bounded(25, low=1)
    """Frames per second of the GIF."""
    device: str = "cpu"
    """Device of the world model's rollout."""

    def __post_init__(self) -> None:
        check_ranges(self)


_PROBE = (
    "import mujoco\n"
    "renderer = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8)\n"
    "renderer.render()\n"
    "renderer.close()\n"
)


def offscreen_gl_environment() -> dict[str, str]:
    """This process's environment with the GL choice of :func:`configure_offscreen_gl` applied (for subprocesses)."""
    environment = dict(os.environ)
    if not environment.get("DISPLAY") and not environment.get("MUJOCO_GL"):
        environment["MUJOCO_GL"] = "osmesa"
        environment.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return environment


def offscreen_rendering_available(timeout: float = 60.0) -> tuple[bool, str]:
    """Whether a ``mujoco.Renderer`` can be made in a fresh process with this module's GL choice.

    Returns:
        (available, reason): the reason names the backend and, when unavailable, the error's last line.
    """
    environment = offscreen_gl_environment()
    backend = environment.get("MUJOCO_GL", "default")
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            env=environment,
        )
    except subprocess.TimeoutExpired:
        return False, f"MuJoCo offscreen rendering (MUJOCO_GL={backend}) did not start within {timeout:.0f} s"
    if done.returncode == 0:
        return True, f"MUJOCO_GL={backend}"
    lines = (done.stderr or done.stdout).strip().splitlines()
    last = lines[-1] if lines else f"exit code {done.returncode}"
    return False, (
        f"no MuJoCo offscreen rendering (MUJOCO_GL={backend}): {last}; install OSMesa (apt-get install libosmesa6) "
        "or set MUJOCO_GL=egl on a GPU machine"
    )


def joint_rmse(predicted: np.ndarray, truth: np.ndarray, task: Task) -> np.ndarray:
    """RMSE over the joint angles (radians) per frame, raw states (N, D) -> (N,)."""
    part = task.layout.joint_pos
    return np.sqrt(np.mean((predicted[:, part] - truth[:, part]) ** 2, axis=-1))


# ----------------------------------------------------------------------------------------------------------
# Scene and rendering
# ----------------------------------------------------------------------------------------------------------


def film_model(task: Task) -> tuple[mujoco.MjModel, int, int]:
    """The task's robot scene (``task.render_model_file()``) with a blue robot (the prediction) and a translucent,
    non-colliding ghost (the truth): the robot's first body attached again under :data:`GHOST_PREFIX`.

    Returns:
        (model, qpos address of the prediction's root joint, qpos address of the ghost's root joint).
    """
    path = str(task.render_model_file())
    spec, ghost = mujoco.MjSpec.from_file(path), mujoco.MjSpec.from_file(path)
    scenery = {geom.name for geom in spec.worldbody.geoms}  # the floor: part of the scene, not of the robot
    for geom in spec.geoms:
        if geom.name not in scenery:
            geom.rgba = PREDICTION_RGBA
    for geom in ghost.geoms:
        geom.rgba = GHOST_RGBA
        geom.contype, geom.conaffinity = 0, 0
    root = spec.joints[0].name
    spec.worldbody.add_frame().attach_body(ghost.worldbody.first_body(), GHOST_PREFIX, "")
    spec.visual.headlight.ambient = (0.45, 0.45, 0.45)  # the MJCF's one overhead light leaves the sides dark
    spec.visual.headlight.diffuse = (0.6, 0.6, 0.6)
    model = spec.compile()
    return model, int(model.joint(root).qposadr[0]), int(model.joint(f"{GHOST_PREFIX}{root}").qposadr[0])


def render_poses(task: Task, predicted_qpos: np.ndarray, truth_qpos: np.ndarray, config: FilmConfig) -> np.ndarray:
    """Renders each pair of poses (N, nq), (N, nq) of ``task.render_pose`` in one scene. Returns (N, height, width,
    3) uint8."""
    model, predicted_adr, ghost_adr = film_model(task)
    nq = predicted_qpos.shape[1]
    data = mujoco.MjData(model)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1  # the robot's geoms are in the collision group 3, hidden by default
    camera = mujoco.MjvCamera()
    camera.distance, camera.azimuth, camera.elevation = (
        config.camera_distance,
        config.camera_azimuth,
        config.camera_elevation,
    )
    frames = np.zeros((len(predicted_qpos), config.height, config.width, 3), dtype=np.uint8)
    renderer = mujoco.Renderer(model, config.height, config.width)
    try:
        for i, (predicted, truth) in enumerate(zip(predicted_qpos, truth_qpos, strict=True)):
            data.qpos[predicted_adr : predicted_adr + nq] = predicted
            data.qpos[ghost_adr : ghost_adr + nq] = truth
            mujoco.mj_kinematics(model, data)
            camera.lookat[:] = (0.0, 0.0, 0.35)
            renderer.update_scene(data, camera, option)
            frames[i] = renderer.render()
    finally:
        renderer.close()  # explicitly: OSMesa errors when the context is freed at interpreter shutdown
    return frames


def strip_figure(frames: np.ndarray, captions: list[str]) -> Figure:
    """The frames (K, H, W, 3) side by side with a caption under each; exactly (K W) x (H + LABEL_HEIGHT) pixels
    at 100 dpi."""
    count, height, width, _ = frames.shape
    dpi = 100
    total_height = height + LABEL_HEIGHT
    figure = Figure(figsize=(count * width / dpi, total_height / dpi), dpi=dpi)
    FigureCanvasAgg(figure)
    for i, (frame, caption) in enumerate(zip(frames, captions, strict=True)):
        axes = figure.add_axes((i / count, LABEL_HEIGHT / total_height, 1 / count, height / total_height))
        axes.imshow(frame, interpolation="nearest")
        axes.set_axis_off()
        figure.text((i + 0.5) / count, 0.5 * LABEL_HEIGHT / total_height, caption, ha="center", va="center")
    return figure


# ----------------------------------------------------------------------------------------------------------
# `mopo film`
# ----------------------------------------------------------------------------------------------------------


@torch.no_grad()
def open_loop(model: Any, states: torch.Tensor, actions: torch.Tensor, history: int, steps: int) -> torch.Tensor:
    """The model's point predictions of rows ``history .. history + steps - 1`` of one span, normalized.

    Args:
        states, actions: Normalized rows (1, history + steps, D) and (1, history + steps, A).

    Returns:
        (steps, D).
    """
    predictions: list[torch.Tensor] = []
    autoregressive_rollout(
        model,
        states,
        actions,
        history,
        steps,
        on_step=lambda _step, prediction, _row: predictions.append(point_prediction(model, prediction)[0]),
    )
    return torch.stack(predictions)


def make_film(config: FilmConfig) -> dict[str, Any]:
    """Runs ``mopo film`` (module docstring); writes the PNG (and the GIF), and a JSON of the numbers beside it.

    Returns:
        ``png``, ``json`` (and ``video``) paths, ``start_row``, ``horizons``, ``joint_rmse`` per shown frame (rad).

    Raises:
        ConfigError: On an empty world model, a model of another task, or no validation span long enough.
    """
    if not config.world_model:
        raise ConfigError("film: world_model is empty; pass world_model=<mopo train-wm run or checkpoint.pt>")
    device = resolve_device(config.device)
    world_model = load_world_model(config.world_model, device)
    task = _poseable_task(world_model.meta.task)
    data = load_imagination_data(world_model, device, config.data_path or None)
    steps = max(config.horizons)
    start, span = _draw_span(config, data, steps)
    normalizer = world_model.normalizer
    truth = normalizer.denormalize_states(span.states[0]).cpu().double().numpy()  # (W, D)
    predicted = truth[config.history - 1 : config.history].repeat(steps + 1, axis=0)
    if steps > 0:
        rolled = open_loop(world_model.model, span.states, span.actions, config.history, steps)
        predicted[1:] = normalizer.denormalize_states(rolled).cpu().double().numpy()
    truth = truth[config.history - 1 : config.history + steps]  # (steps + 1, D): row h is h steps ahead
    shown = list(config.horizons) if not config.video else list(range(steps + 1))
    truth_qpos = task.render_pose(truth[shown])
    frames = render_poses(task, task.render_pose(predicted[shown], reference=truth[shown]), truth_qpos, config)
    rmse = joint_rmse(predicted, truth, task)
    index = {h: i for i, h in enumerate(shown)}
    strip = frames[[index[h] for h in config.horizons]]
    captions = [f"h = {h}\njoint RMSE {rmse[h]:.3f} rad" for h in config.horizons]
    run = Path(config.world_model)
    out = Path(config.out) if config.out else (run if run.is_dir() else run.parent) / "film.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    figure = strip_figure(strip, captions)
    atomic_write(out, lambda tmp: figure.savefig(tmp, format="png", dpi=100))
    summary: dict[str, Any] = {
        "png": str(out),
        "world_model": str(world_model.path),
        "dataset": str(data.dataset.path),
        "start_row": start,
        "history": config.history,
        "horizons": list(config.horizons),
        "joint_rmse": [float(rmse[h]) for h in config.horizons],
        "joint_rmse_per_step": rmse.tolist(),
        "units": "radians, RMSE over the 12 joint angles",
    }
    if config.video:
        summary["video"] = str(_write_gif(out.with_suffix(".gif"), frames, config.fps))
    summary["provenance"] = provenance(to_dict(config), seed=config.seed)
    json_path = atomic_write_json(out.with_suffix(".json"), summary)
    summary["json"] = str(json_path)
    return summary


def _poseable_task(name: str) -> Task:
    """The task ``name``, when it can be posed (``Task.render_model_file``).

    Raises:
        ConfigError: If the task cannot be posed.
    """
    task = make_task(name)
    try:
        task.render_model_file()
    except NotImplementedError as error:
        raise ConfigError(f"film: {error}; film a world model of a task that can be posed, e.g. anymal") from error
    return task


def _draw_span(config: FilmConfig, data: ImaginationData, steps: int) -> tuple[int, Batch]:
    """A seeded validation span of ``history + steps`` rows (at least one step): its start row and its rows.

    Raises:
        ConfigError: If no validation segment is long enough.
    """
    starts = data.val.long_horizon_starts(config.history, max(steps, 1))
    if starts.size == 0:
        longest = int(data.dataset.segment_lengths[data.val.segment_ids].max())
        raise ConfigError(
            f"film: no validation segment of {data.dataset.path} has {config.history} + {steps} rows (the longest "
            f"has {longest}); lower the largest horizon or collect longer segments"
        )
    start = int(np.random.default_rng(config.seed).choice(starts))
    return start, data.val.rows(np.array([start]), config.history + max(steps, 1))


def _write_gif(path: Path, frames: np.ndarray, fps: int) -> Path:
    """Every frame (T, H, W, 3) as a GIF at ``fps`` (atomically)."""
    import imageio.v3 as iio  # only for video=true

    return atomic_write(path, lambda tmp: iio.imwrite(tmp, frames, extension=".gif", duration=1000 / fps))
