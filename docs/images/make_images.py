"""Remake the README's two images (from the repository root, about 10 s):

    python docs/images/make_images.py            # both
    python docs/images/make_images.py --only plot

- ``run.png``: three MuJoCo-rendered frames of the hull (``models/auv_pitch/scene.xml``, seen from the
  side) in the run of docs/logs.md's viewing example, ``auvmj run --controller i_1st --amplitude-deg
  2.5 --step-time 1 --duration 15 --mode realistic``: before the step, with the stern plane on its
  25 deg end stop, and holding the new pitch. The pitch and plane angle of each frame are the
  episode's own signals at that time; the hull's pitch is drawn magnified (``--pitch-gain``, default
  4: a 2.5 deg pitch of a 0.7 m hull is hardly visible), the plane's angle as it is.
- ``fig9.png``: ``auvmj plot --out docs/images/fig9.png --overwrite`` (the paper's Fig. 9 recomputed).

Rendering needs an OpenGL context without a display: MUJOCO_GL=egl, else osmesa (the first that
works here is used; set MUJOCO_GL yourself to choose).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SCENE = ROOT / "models" / "auv_pitch" / "scene.xml"
FRAMES_S = (0.5, None, 15.0)  # s: before the step (at 1 s), None: when the plane is deflected most, settled


def _gl_backend() -> str:
    """The first of egl, osmesa that can make a context in a fresh process (a failed backend
    cannot be swapped within one process)."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    probe = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        if subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True).returncode == 0:
            return backend
    raise SystemExit("make_images: error: no OpenGL backend works here (tried MUJOCO_GL=egl and osmesa)")


def render_run(out: Path, pitch_gain: float = 4.0, width: int = 480, height: int = 300) -> Path:
    backend = _gl_backend()
    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco
    import numpy as np

    from auvmj.sim.episode import run_episode
    from auvmj.sim.setup import step_config
    from controllers import make

    episode = run_episode(step_config(make("i_1st"), math.radians(2.5), step_time_s=1.0, duration_s=15.0,
                                        mode="realistic"))
    t, theta, delta = (np.asarray(episode.signals[k]) for k in ("t", "theta", "delta"))
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    pitch = model.joint("pitch").qposadr[0]
    plane = model.joint("stern_plane_hinge").qposadr[0]
    fig, axes = plt.subplots(1, len(FRAMES_S), figsize=(3.2 * len(FRAMES_S), 2.4), dpi=110)
    camera = mujoco.MjvCamera()  # closer than the scene's "side" camera, a little above the hull's axis
    camera.lookat[:] = (-0.08, 0.0, 0.0)
    camera.distance, camera.azimuth, camera.elevation = 0.85, -90.0, -12.0
    with mujoco.Renderer(model, height, width) as renderer:
        for ax, when in zip(axes, FRAMES_S):
            k = int(np.argmax(np.abs(delta))) if when is None else min(int(np.searchsorted(t, when)), len(t) - 1)
            data.qpos[:] = model.qpos0
            data.qpos[pitch] = pitch_gain * theta[k]
            data.qpos[plane] = delta[k]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            ax.imshow(renderer.render())
            ax.set_axis_off()
            ax.set_title(f"t = {t[k]:.2f} s: pitch {math.degrees(theta[k]):.2f} deg,\n"
                         f"stern plane {math.degrees(delta[k]):.1f} deg", fontsize=8)
    fig.suptitle(f"auvmj run --controller i_1st --amplitude-deg 2.5 --step-time 1 --mode realistic "
                 f"(pitch drawn x{pitch_gain:g}; MuJoCo, MUJOCO_GL={backend})", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_fig9(out: Path) -> Path:
    subprocess.run([sys.executable, "-m", "auvmj", "plot", "--out", str(out), "--overwrite"], check=True, cwd=ROOT)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("run", "plot"), help="remake one image only")
    parser.add_argument("--out-dir", type=Path, default=HERE, help="where to write (default: docs/images/)")
    parser.add_argument("--pitch-gain", type=float, default=4.0, help="how much the drawn pitch is magnified")
    parser.add_argument("--size", default="480x300", help="each rendered frame, WIDTHxHEIGHT pixels (default 480x300)")
    args = parser.parse_args(argv)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "run"):
        width, height = (int(v) for v in args.size.split("x"))
        print("wrote", render_run(args.out_dir / "run.png", pitch_gain=args.pitch_gain, width=width, height=height))
    if args.only in (None, "plot"):
        print("wrote", plot_fig9(args.out_dir / "fig9.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
