"""Offscreen rendering of arm rollouts with MuJoCo's renderer.

Headless by default: `import armjax` sets `MUJOCO_GL=egl` unless it is set.
The target marker and the obstacles are placed from the episode's task state,
so a frame shows exactly what the policy saw.
"""

from __future__ import annotations

import warnings
from pathlib import Path
import jax
import mujoco
import numpy as np

from armjax.artifacts import Run
from armjax.evaluate import make_actor, rollout_episodes


def _quat_z_to(direction: np.ndarray) -> np.ndarray:
    """A quaternion turning +z onto `direction`."""
    quat = np.zeros(4)
    n = np.linalg.norm(direction)
    if n < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_quatZ2Vec(quat, direction / n)
    return quat


class SceneRenderer:
    """Renders frames of the reach scene for given joint angles, target and obstacles."""

    def __init__(self, model: mujoco.MjModel, width: int = 480, height: int = 360, camera: str = "front",
                 fast: bool = False):
        self.model = model
        # fast: no shadows or reflections, about 4x the frame rate of software
        # (CPU) OpenGL, where each of those is an extra pass over the scene
        self.fast = fast
        # the scene's obstacle bodies: obstacle_0, obstacle_1, ...
        self.slots = sum(model.body(i).name.startswith("obstacle_") for i in range(model.nbody))
        self.data = mujoco.MjData(model)
        self.renderer = mujoco.Renderer(model, height, width)
        self.camera = camera
        self._target = model.body("target").mocapid[0]
        self._slots = [model.body(f"obstacle_{i}").mocapid[0] for i in range(self.slots)]
        self._sphere = [model.geom(f"obstacle_{i}_sphere").id for i in range(self.slots)]
        self._capsule = [model.geom(f"obstacle_{i}_capsule").id for i in range(self.slots)]

    def set_task(self, target: np.ndarray, obstacles: dict | None) -> None:
        m, d = self.model, self.data
        d.mocap_pos[self._target] = target
        for i in range(self.slots):
            active = obstacles is not None and bool(obstacles["active"][i])
            d.mocap_pos[self._slots[i]] = obstacles["center"][i] if active else (0.0, 0.0, -10.0)
            if not active:
                continue
            half = np.asarray(obstacles["half_axis"][i])
            length = float(np.linalg.norm(half))
            capsule = length > 1e-6
            r = float(obstacles["radius"][i])
            m.geom_rgba[self._sphere[i], 3] = 0.0 if capsule else 0.6
            m.geom_rgba[self._capsule[i], 3] = 0.6 if capsule else 0.0
            m.geom_size[self._sphere[i], 0] = r
            m.geom_size[self._capsule[i], :2] = (r, max(length, 1e-6))
            d.mocap_quat[self._slots[i]] = _quat_z_to(half)

    def frame(self, qpos: np.ndarray, markers: np.ndarray | None = None) -> np.ndarray:
        """The scene at joint angles `qpos`; `markers` (M, 3): small spheres,
        e.g. a planned end-effector path."""
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        scene = self.renderer.scene
        if self.fast:
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
                scene.flags[flag] = False
        for p in ([] if markers is None else markers[: scene.maxgeom - scene.ngeom]):
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.006, 0, 0]),
                                np.asarray(p, np.float64), np.eye(3).ravel(), np.array([0.1, 0.4, 1.0, 0.8], np.float32))
            scene.ngeom += 1
        return self.renderer.render()


def render_policy_video(run: Run, path: Path, episodes: int = 4, seed: int = 0, fps: int | None = None,
                        fast: bool = False) -> Path:
    """Deterministic rollouts of a trained run (`armjax.artifacts.Run`) to an mp4
    (`fast`: without shadows and reflections)."""
    env = run.env
    act = make_actor(run.trainer, run.params, run.obs_stats, deterministic=True)
    out, trace = jax.jit(lambda k: rollout_episodes(env, act, k, episodes, record=True))(jax.random.PRNGKey(seed))
    trace = jax.device_get(trace)
    out = jax.device_get(out)
    frames = episode_frames(env.model, out, trace, fast=fast)
    write_video(path, frames, fps or int(round(1.0 / env.config.ctrl_dt)))
    return Path(path)


def episode_frames(model: mujoco.MjModel, out: dict, trace: dict, fast: bool = False,
                   markers: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """The frames of recorded episodes (`rollout_episodes(..., record=True)`,
    on the host), each up to its end and then held briefly; `markers`: per
    episode, points drawn in every frame of it."""
    renderer, frames = SceneRenderer(model, fast=fast), []
    try:
        for e in range(len(out["length"])):
            obstacles = None if trace["obstacles"] is None else {k: v[e] for k, v in trace["obstacles"].items()}
            renderer.set_task(trace["target"][0, e], obstacles)
            for t in range(int(out["length"][e])):
                frames.append(renderer.frame(trace["qpos"][t, e], None if markers is None else markers[e]))
            frames.extend([frames[-1]] * 10)  # hold the final pose briefly
    finally:
        renderer.renderer.close()  # now, not in a destructor at interpreter exit
    return frames


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    import imageio.v2 as imageio

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # imageio starts ffmpeg as a subprocess, which execs at once: JAX's
        # warning about forking a multithreaded process does not apply
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
        with imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
            for f in frames:
                w.append_data(f)
