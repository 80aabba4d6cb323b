"""The task pictures of the documentation: docs/img/<task>.png.

    MUJOCO_GL=egl python tools/docs_stills.py [--tasks arm_reach ...] [--out docs/img]

For each registered task (`armjax.envs.names()`), its first held-out scene
(`armjax.scenes.scene_set`) is drawn twice by MuJoCo's offscreen renderer:
the start pose with the target (the green sphere, the 2 cm success radius)
and the obstacles (red), and a collision-free
goal pose that reaches the target (batched IK, `armjax.planning.solve_ik`).
For the tracking tasks the planned end-effector path (IK → OMPL → TOPP-RA,
`armjax.planning.plan_trajectory`) is drawn as blue dots in both panels.
Where no OpenGL context can be made (no EGL or OSMesa), the arm's collision
capsules are drawn from the kinematic chain with matplotlib instead.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from armjax import envs, scenes  # noqa: E402
from armjax.planning import OMPLConfig, plan_trajectory, solve_ik  # noqa: E402

# the tracking tasks train on banks planned ahead (banks/*.npz, not in the
# repository); their pictures plan one scene of the task the bank is drawn from
SCENE_TASK = {"arm_track": "arm_reach_obstacles", "arm_track_workspace": "arm_reach_obstacles_workspace"}
PLANNED = set(SCENE_TASK)
PANEL = (400, 300)  # width, height of each rendered panel


def scene(task: str, index: int):
    """(env, one held-out first state) of `task`'s scenes."""
    env = envs.make(SCENE_TASK.get(task, task), physics="chain")
    states = scenes.scene_set(env, index + 1)
    return env, jax.tree.map(lambda x: x[index], states)


def obstacles_of(state) -> dict | None:
    obs = state.info.get("obstacles")
    return None if obs is None else jax.device_get(obs)


def goal_pose(env, state) -> tuple[np.ndarray, np.ndarray]:
    """(goal configuration, the IK solutions) for the scene's target, nearest the start first."""
    ik = solve_ik(env, state.info["target"], state.info.get("obstacles"), state.physics.ctrl,
                  key=jax.random.PRNGKey(0))
    ik = jax.device_get(ik)
    valid = np.asarray(ik.qpos)[np.asarray(ik.valid)]
    if not len(valid):
        raise RuntimeError("IK found no collision-free goal for this scene; try another --scene")
    return valid[0], valid


def planned_path(env, state, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the trajectory's joint targets (T, nq), its end-effector points (T, 3))."""
    _, traj = plan_trajectory(env, state, OMPLConfig(), goals)
    if traj is None:
        raise RuntimeError("no plan for this scene; try another --scene")
    q = np.asarray(traj.q)
    ee = np.asarray(jax.vmap(env.chain.ee_pos)(jnp.asarray(q, jnp.float32)))
    return q, ee


def render_panels(env, state, poses: list[np.ndarray], markers: np.ndarray | None) -> list[np.ndarray]:
    from armjax.render import SceneRenderer

    renderer = SceneRenderer(env.model, width=PANEL[0], height=PANEL[1])
    try:
        renderer.set_task(np.asarray(state.info["target"]), obstacles_of(state))
        return [renderer.frame(np.asarray(q, np.float64), markers) for q in poses]
    finally:
        renderer.renderer.close()


def draw_capsules(env, state, poses: list[np.ndarray], markers: np.ndarray | None) -> list[np.ndarray]:
    """The fallback without OpenGL: link capsules as thick lines, seen from the front camera's side."""
    model = env.model
    out = []
    for q in poses:
        import mujoco

        data = mujoco.MjData(model)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        fig = plt.figure(figsize=(PANEL[0] / 100, PANEL[1] / 100), dpi=100)
        ax = fig.add_subplot(projection="3d")
        for g in range(model.ngeom):
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE or model.geom_bodyid[g] == 0:
                continue
            if model.geom_rgba[g, 3] == 0:
                continue
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            a, b = data.geom_xpos[g] - axis, data.geom_xpos[g] + axis
            ax.plot(*zip(a, b), lw=model.geom_size[g, 0] * 400, color="0.6", solid_capstyle="round")
        ax.scatter(*np.asarray(state.info["target"]), color="tab:green", s=30)
        obs = obstacles_of(state)
        if obs is not None:
            for c, r, act in zip(obs["center"], obs["radius"], obs["active"]):
                if act:
                    ax.scatter(*c, color="tab:red", s=float(r) * 8000, alpha=0.6)
        if markers is not None:
            ax.scatter(*markers.T, color="tab:blue", s=3)
        ax.set_xlim(-0.5, 0.5), ax.set_ylim(-0.5, 0.5), ax.set_zlim(0, 0.9)
        xx, yy = np.meshgrid([-0.5, 0.5], [-0.5, 0.5])
        ax.plot_surface(xx, yy, np.zeros_like(xx), color="0.85", alpha=0.5)  # the table
        ax.view_init(elev=20, azim=-20)
        ax.set_axis_off()
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return out


def still(task: str, index: int) -> Image.Image:
    env, state = scene(task, index)
    start = np.asarray(state.physics.qpos)
    goal, goals = goal_pose(env, state)
    markers = None
    if task in PLANNED:
        q, markers = planned_path(env, state, goals)
        goal = q[-1]
    try:
        panels = render_panels(env, state, [start, goal], markers)
    except Exception as e:  # no OpenGL context on this machine
        print(f"  offscreen rendering failed ({type(e).__name__}: {e}); drawing capsules instead")
        panels = draw_capsules(env, state, [start, goal], markers)
    titles = ("start pose", "planned path, goal pose" if task in PLANNED else "a goal pose at the target")
    fig, axes = plt.subplots(1, 2, figsize=(2 * PANEL[0] / 100, PANEL[1] / 100 + 0.3), dpi=100)
    for ax, img, title in zip(axes, panels, titles):
        ax.imshow(img)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.suptitle(task, fontsize=10, y=0.99)
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.005, top=0.88, wspace=0.02)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    buf.seek(0)
    # a 256-colour palette keeps each picture well under 150 KB
    return Image.open(buf).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                                      dither=Image.Dither.NONE)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="*", default=list(envs.names()))
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    p.add_argument("--scene", type=int, default=0, help="which held-out scene (index)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for task in args.tasks:
        path = args.out / f"{task}.png"
        still(task, args.scene).save(path, optimize=True)
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {path.stat().st_size // 1024} KB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
