"""Offscreen EGL frame rate of the drawn scene against the scene before issue 13 (plain boxes and spheres
on a checker road, shadows, a free camera) and against itself with shadows on, measured in one run on the
same states; and the still frames of each view in docs/views/.

    PYTHONPATH=tests python benchmarks/render_views.py [--stills docs/views] [--git-ref adbffbc]
    python benchmarks/render_views.py --smoke    # 4 frames per scene, one block, no video: that it runs

The old scene's XML is read from git (`--git-ref`, the last commit before the drawn scene). Rates are
frames per second of MuJoCo's `update_scene` + `render` at 640 x 360, the median of 5 alternating blocks.
"""

from __future__ import annotations

import argparse
import copy
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import mjarl  # noqa: F401  (sets MUJOCO_GL=egl: mujoco is imported after it, in the functions)
from mjarl.sim.vehicle import load_highway
from mjarl.sim.views import ViewFramer
from mjarl.testing.cases import Case, replay
from mjarl.viz.video import render_video, still_frame

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "tests" / "data" / "case_coaster_pre_layout.json"


def _old_model(ref: str):
    import mujoco

    folder = Path(tempfile.mkdtemp())
    for name in ("car.xml", "highway.xml"):
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:assets/{name}"], capture_output=True,
                              text=True, check=True).stdout
        (folder / name).write_text(text)
    return mujoco.MjModel.from_xml_path(str(folder / "highway.xml"))


def _rate(model, qpos: np.ndarray, framed: bool) -> float:
    """Frames per second over `qpos` rows: the new scene through its framed chase camera, the old one
    through the free camera it used."""
    import mujoco

    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, 360, 640)
    framer = ViewFramer.of(model)
    camera = mujoco.MjvCamera()
    camera.type, camera.azimuth, camera.elevation = mujoco.mjtCamera.mjCAMERA_FREE, 25.0, -14.0
    t0 = time.perf_counter()
    for row in qpos:
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        if framed:
            framer.frame(model, data, 640 / 360)
            renderer.update_scene(data, camera="chase")
        else:
            camera.lookat[:] = [data.qpos[0], 0.0, 0.8]
            camera.distance = 40.0
            renderer.update_scene(data, camera=camera)
        renderer.render()
    rate = len(qpos) / (time.perf_counter() - t0)
    renderer.close()
    return rate


def main(argv: list[str] | None = None) -> None:
    """Measure, print JSON, write the stills."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--stills", default=None, help="folder for chase.png, side.png, top.png, chase_impact.png")
    parser.add_argument("--git-ref", default="adbffbc")
    parser.add_argument("--smoke", action="store_true", help="4 frames per scene, one block, no video (CI)")
    args = parser.parse_args(argv)
    blocks = 1 if args.smoke else 5
    sys.path.insert(0, str(ROOT / "tests"))
    result = replay(Case.load(CASE), follower="followers_for_tests:coaster", trace=True)  # named here, not by the file
    trace, hit = result.trace, result.collision_step
    new, old = load_highway().model, _old_model(args.git_ref)
    shadowed = copy.copy(new)
    shadowed.light_castshadow[:] = 1  # what the drawn geoms cost where a shadow pass draws them twice
    rates: dict[str, list[float]] = {"before": [], "after": [], "after_with_shadows": []}
    qpos = trace["qpos"][:4] if args.smoke else trace["qpos"]
    for _ in range(blocks):
        rates["before"].append(_rate(old, qpos, framed=False))
        rates["after"].append(_rate(new, qpos, framed=True))
        rates["after_with_shadows"].append(_rate(shadowed, qpos, framed=True))
    report: dict = {name: round(float(np.median(r)), 1) for name, r in rates.items()}
    report["after/before"] = round(report["after"] / report["before"], 3)
    if not args.smoke:
        with tempfile.TemporaryDirectory() as tmp:
            video = render_video(trace, Path(tmp) / "v.mp4", collision_step=hit, slow_motion=4)
        report["render_video_render_fps"] = round(video["render_fps"], 1)
        report["render_video_frames"] = video["frames"]
    print(json.dumps(report))
    if args.stills:
        out = Path(args.stills)
        out.mkdir(parents=True, exist_ok=True)
        before = max(0, hit - 75)  # 3 s before the impact
        for view in ("chase", "side", "top"):
            still_frame(trace, before, out / f"{view}.png", camera=view, title="case", collision_step=hit)
        still_frame(trace, hit, out / "chase_impact.png", camera="chase", title="case", collision_step=hit)


if __name__ == "__main__":
    main()
