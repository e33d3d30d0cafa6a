"""Render drawing.mp4 from a drawing run's scene.xml and log.npz (run as a child process).

    python -m spikeosc.experiments.draw_video DIR [FPS]

MUJOCO_GL must be set by the caller (egl or osmesa): MuJoCo picks its GL backend once per
process. The run is replayed from the logged MuJoCo state (qpos and the shaker's pose) at FPS
frames per second of robot time; each frame shows, side by side, an oblique view of the robot and
the shaking surface and a top view that follows the surface. The ink is drawn on the surface as
lines through the pen's logged contact points (stored in the surface frame, so the ink
moves with the surface), the desired shape as a faint line.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import mujoco
import numpy as np

HEIGHT, WIDTH = 480, 640
INK_RGBA = np.array([0.1, 0.2, 0.75, 1.0], dtype=np.float32)
SHAPE_RGBA = np.array([0.55, 0.55, 0.55, 0.6], dtype=np.float32)


def _add_line(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, width_px: float, rgba: np.ndarray) -> bool:
    # Lines, not capsules: software GL (llvmpipe, OSMesa) tessellates every capsule, which made
    # a frame with a thousand ink segments take seconds; lines cost next to nothing.
    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.zeros(9), rgba)
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width_px, a, b)
    scene.ngeom += 1
    return True


def render(out: Path, fps: int = 30) -> Path:
    import imageio.v2 as imageio

    out = Path(out)
    m = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, WIDTH)
    m.vis.global_.offheight = max(m.vis.global_.offheight, HEIGHT)
    m.vis.headlight.ambient[:] = [0.35, 0.35, 0.35]
    m.vis.headlight.diffuse[:] = [0.45, 0.45, 0.45]
    d = mujoco.MjData(m)
    log = np.load(out / "log.npz")
    t = log["t"]
    qpos = log["qpos_full"][:, 0]
    shaker = log["shaker_pos"][:, 0]
    origin, rot = log["surface_origin"][:, 0], log["surface_rot"][:, 0]
    pen = log["pen_local"][:, 0]
    inked = (log["normal_force"][:, 0] > 1e-3) & (t >= float(log["t_draw"]))
    shape = np.asarray(log["shape_points"])
    mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "shaker")]
    dt = float(t[1] - t[0])
    every = max(1, int(round(1.0 / (fps * dt))))
    ink_every = max(1, int(round(0.01 / dt)))  # one ink point per 10 ms of robot time

    renderer = mujoco.Renderer(m, HEIGHT, WIDTH, max_geom=20000)
    side = mujoco.MjvCamera()
    side.type = mujoco.mjtCamera.mjCAMERA_FREE
    side.lookat[:] = [0.25, 0.0, -0.24]
    side.distance, side.azimuth, side.elevation = 0.8, -130.0, -30.0
    top = mujoco.MjvCamera()
    top.type = mujoco.mjtCamera.mjCAMERA_FREE
    # Azimuth 90 looking straight down: +x to the right, +y up, as in drawing.png.
    top.distance, top.azimuth, top.elevation = 0.42, 90.0, -89.9
    path = out / "drawing.mp4"
    tmp = out / ".drawing.tmp.mp4"
    writer = imageio.get_writer(str(tmp), fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                ffmpeg_log_level="error")
    try:
        for k in range(0, len(t), every):
            d.qpos[:] = qpos[k]
            d.mocap_pos[mocap] = shaker[k]
            mujoco.mj_forward(m, d)
            o, R = origin[k], rot[k]
            lift = R[:, 2] * 4e-4  # ink sits just above the paper
            idx = np.flatnonzero(inked[: k + 1])[::ink_every]
            pts = o + (pen[idx] * [1.0, 1.0, 0.0]) @ R.T + lift if len(idx) else np.zeros((0, 3))
            gaps = np.diff(idx) > 2 * ink_every  # do not join across a lift-off
            shp = o + np.c_[shape, np.zeros(len(shape))] @ R.T + lift * 0.5
            frames = []
            for cam in (side, top):
                if cam is top:
                    top.lookat[:] = o
                renderer.update_scene(d, camera=cam)
                sc = renderer.scene
                sc.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                sc.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                for a, b in zip(shp[:-1:4], shp[4::4]):
                    _add_line(sc, a, b, 1.5, SHAPE_RGBA)
                for i in range(len(pts) - 1):
                    if not gaps[i]:
                        _add_line(sc, pts[i], pts[i + 1], 3.0, INK_RGBA)
                frames.append(renderer.render())
            writer.append_data(np.concatenate(frames, axis=1))
    finally:
        writer.close()
        renderer.close()
    os.replace(tmp, path)
    return path


if __name__ == "__main__":
    target = Path(sys.argv[1])
    fps = int(sys.argv[2]) if len(sys.argv) > 2 else 30
    try:
        print(render(target, fps))
    except Exception as exc:  # reported to the parent as one line
        print(f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}", file=sys.stderr)
        sys.exit(1)
