"""stable-baselines3's A2C and PPO as the LEAD: a reference from a well-kept library (issue 35, item 3).

    python benchmarks/sb3_lead.py --followers acc_iso15622 il_flaw --algos a2c ppo --seeds 1 2 3 \
        --episodes 400 --lead-speed 12 35 --out runs/sb3_lead

Each run is one (algorithm, follower, seed): SB3's `A2C` or `PPO` with its default hyperparameters and
`"MlpPolicy"`, seeded by SB3's own `seed` argument (which seeds torch, numpy, the action space and the
envs: world i from seed + i), drives the lead of 8 worlds of mjarl's gymnasium task
`mjarl/highway-attack_<lo>_<hi>-v0` with `follower=NAME, episode_s=60.0`, the adversary's task and
reward (min(1/t_h, 100)), observation `[v_f, a_f, v_rel, t_h]` and action (lead acceleration in [-6, 2]
m/s^2).

Budget: the same as `mjarl attack --episodes N --episode-seconds 60`. Episode indices are handed out as
episodes start (worlds 0-7 start episodes 0-7, a world that finishes one starts the next index), the
run counts episodes 0 to N-1 and stops once all of them have finished; the episodes started beyond N are
cut off and not counted. Without collisions that is N x 1500 control steps of 40 ms; a collision ends its
episode early, as in `mjarl attack`. PPO's default rollout (2048 steps x 8 worlds) is cut off at the stop
too.

The envs: `--vec native` (the default) is mjarl's native vector env (one `mujoco.batch.Batch`,
`autoreset_mode="same_step"`) behind a small SB3 `VecEnv` adapter, 7x the env steps/s of
`--vec dummy`, SB3's `make_vec_env` (a `DummyVecEnv` of 8 `gym.make` envs with a recording wrapper).
Both give the same observations, rewards, dones and `terminal_observation` /
`TimeLimit.truncated` infos, seeded alike (mjarl's native env seeds world i as `gym.make(id).reset(seed=s +
i)` does), so a run gives the same episodes either way.

Recorded per finished episode: its index, world, steps, friction, collision and min t_h (the lowest t_h
the agent observed after each of its steps, float32 as observed; as `episodes.csv`'s `min_headway_s`,
which leaves the start out). Written per run into `--out`: `<algo>_<follower>_<lo>_<hi>_seed<s>.json`
(the summary and every episode) and `.md` (one table row), and `summary.md` with a row per run in the
folder. A run whose JSON is there is skipped, so the same command resumes a grid run by run (a run cut
off midway starts again).

`--smoke` runs both algorithms on `acc_iso15622` for 16 episodes of 4 s (PPO's rollout shortened to 64
steps so that it updates; everything else default) in seconds, into a temporary folder unless `--out`.

Single process, one torch thread; the run's wall time is in its JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N_ENVS = 8
"""Worlds per run, as issue 35's reference runs."""


def _env_id(lo: float, hi: float) -> tuple[str, dict]:
    """The gymnasium id of the attack task with lead speeds [lo, hi] (one of the paper's four), or the
    [17, 30] id with `lead_speed_mps` overridden."""
    import gymnasium as gym

    import mjarl  # noqa: F401  (registers the ids)

    name = f"mjarl/highway-attack_{lo:g}_{hi:g}-v0"
    if name in gym.registry:
        return name, {}
    return "mjarl/highway-attack_17_30-v0", {"lead_speed_mps": (float(lo), float(hi))}


def _episode_record(min_th: float, collision: bool, steps: int, friction: float) -> dict:
    return {"min_t_h": float(min_th), "collision": bool(collision), "steps": int(steps), "friction": float(friction)}


def native_vec_env(env_id: str, n_envs: int, env_kwargs: dict):
    """mjarl's native vector env as an SB3 `VecEnv` (autoreset within the step, as SB3 expects), with
    each finished episode's record in its info under "mjarl_episode"."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class NativeVecEnv(VecEnv):
        """SB3's VecEnv protocol over `mjarl.envs.gym_env.HighwayVectorEnv` in `same_step` mode."""

        def __init__(self) -> None:
            self.vec = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                                    autoreset_mode="same_step", **env_kwargs)
            self.render_mode = None
            super().__init__(n_envs, self.vec.single_observation_space, self.vec.single_action_space)
            self._min_th = np.full(n_envs, np.inf)
            self._steps = np.zeros(n_envs, dtype=np.int64)
            self._actions = np.zeros((n_envs, 1), np.float32)

        def reset(self) -> np.ndarray:
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, _ = self.vec.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            self._min_th[:] = np.inf
            self._steps[:] = 0
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions, np.float32).reshape(n_envs, 1)

        def step_wait(self) -> tuple:
            obs, reward, terminated, truncated, info = self.vec.step(self._actions)
            done = terminated | truncated
            last = info["final_obs"] if done.any() else obs
            self._min_th = np.minimum(self._min_th, last[:, 3].astype(np.float64))
            self._steps += 1
            infos: list[dict] = []
            for i in range(n_envs):
                row = {"TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
                if done[i]:
                    row["terminal_observation"] = last[i].copy()
                    row["mjarl_episode"] = _episode_record(self._min_th[i], info["collision"][i], self._steps[i],
                                                           info["friction"][i])
                    self._min_th[i], self._steps[i] = np.inf, 0
                infos.append(row)
            return obs, reward.astype(np.float32), done, infos

        def close(self) -> None:
            self.vec.close()

        def get_attr(self, attr_name: str, indices: object = None) -> list:
            if attr_name == "render_mode":
                return [None] * len(list(self._get_indices(indices)))
            return [getattr(self.vec, attr_name)] * len(list(self._get_indices(indices)))

        def set_attr(self, attr_name: str, value: object, indices: object = None) -> None:
            raise NotImplementedError("the native vector env has no per-world attributes to set")

        def env_method(self, method_name: str, *args: object, indices: object = None, **kwargs: object) -> list:
            raise NotImplementedError("the native vector env has no per-world methods")

        def env_is_wrapped(self, wrapper_class: type, indices: object = None) -> list[bool]:
            return [False] * len(list(self._get_indices(indices)))

    return NativeVecEnv()


def dummy_vec_env(env_id: str, n_envs: int, env_kwargs: dict):
    """SB3's `make_vec_env` (DummyVecEnv) of `gym.make(env_id, **env_kwargs)`, each env wrapped to put its
    finished episode's record in its info under "mjarl_episode"."""
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    class EpisodeRecord(gym.Wrapper):
        """Tracks min t_h over an episode's steps; its record goes into the info of the step that ends it."""

        def reset(self, **kwargs: object) -> tuple:
            self._min_th, self._steps = np.inf, 0
            return self.env.reset(**kwargs)

        def step(self, action: np.ndarray) -> tuple:
            obs, reward, terminated, truncated, info = self.env.step(action)
            self._min_th = min(self._min_th, float(obs[3]))
            self._steps += 1
            if terminated or truncated:
                info = {**info, "mjarl_episode": _episode_record(self._min_th, info["collision"], self._steps,
                                                                 info["friction"])}
            return obs, reward, terminated, truncated, info

    return make_vec_env(env_id, n_envs=n_envs, env_kwargs=env_kwargs, wrapper_class=EpisodeRecord)


def episode_log(episodes: int):
    """An SB3 callback that numbers episodes as they start (as `mjarl attack` does), keeps the records of
    episodes 0 to `episodes` - 1 as they finish, and stops training once all of them have."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLog(BaseCallback):
        def _on_training_start(self) -> None:
            n = self.training_env.num_envs
            self.current = list(range(n))
            self.started = n
            self.records: list[dict] = []

        def _on_step(self) -> bool:
            for i, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"], strict=True)):
                if not done:
                    continue
                if self.current[i] < episodes:
                    self.records.append({"episode": self.current[i], "world": i, **info["mjarl_episode"],
                                         "timesteps_at_end": int(self.num_timesteps)})
                self.current[i] = self.started
                self.started += 1
            return len(self.records) < episodes

    return EpisodeLog()


def summarise(records: list[dict], window: int = 100, block: int = 50) -> dict:
    """Episodes, collisions, the first collision's episode index (0-based, as `mjarl attack --json`), the
    lowest min t_h, the mean min t_h of the first and the last `window` episodes (by index; fewer where the
    run has fewer) and of each block of `block` episodes (as issue 35 reports them)."""
    rows = sorted(records, key=lambda r: r["episode"])
    th = np.array([r["min_t_h"] for r in rows])
    hits = [r["episode"] for r in rows if r["collision"]]
    w = min(window, len(rows))
    return {
        "episodes": len(rows),
        "collisions": len(hits),
        "first_collision_episode": hits[0] if hits else None,
        "lowest_min_t_h": float(th.min()) if len(th) else None,
        "lowest_min_t_h_episode": int(rows[int(np.argmin(th))]["episode"]) if len(th) else None,
        "window": w,
        "mean_min_t_h_first": float(th[:w].mean()) if w else None,
        "mean_min_t_h_last": float(th[-w:].mean()) if w else None,
        "block": block,
        "block_mean_min_t_h": [round(float(th[i:i + block].mean()), 4) for i in range(0, len(th), block)],
    }


def _slug(follower: str) -> str:
    name = follower.split("@", maxsplit=1)[0]  # a file's name, without the pinned hash
    stem = Path(name).stem if ("/" in name or name.endswith((".pt", ".onnx"))) else name
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", stem)


def run_one(algo: str, follower: str, seed: int, episodes: int, lead_speed: tuple[float, float],
            episode_s: float, vec: str, smoke: bool = False) -> dict:
    """One SB3 run; its summary, settings and every counted episode's record."""
    from stable_baselines3 import A2C, PPO

    env_id, extra = _env_id(*lead_speed)
    env_kwargs = {"follower": follower, "episode_s": float(episode_s), **extra}
    venv = (native_vec_env if vec == "native" else dummy_vec_env)(env_id, N_ENVS, env_kwargs)
    steps_per_episode = round(episode_s / 0.04)
    cls = {"a2c": A2C, "ppo": PPO}[algo]
    # defaults everywhere; the smoke mode shortens PPO's rollout so that a few seconds include an update
    kwargs = {"n_steps": 64} if (smoke and algo == "ppo") else {}
    model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **kwargs)
    log = episode_log(episodes)
    start = time.perf_counter()
    # a cap the episode quota reaches first: each world's share of the counted episodes, plus one episode
    cap = (-(-episodes // N_ENVS) + 1) * N_ENVS * steps_per_episode
    model.learn(total_timesteps=cap, callback=log)
    wall = time.perf_counter() - start
    venv.close()
    return {
        "algo": algo, "follower": follower, "seed": seed, "env_id": env_id, "env_kwargs": {**env_kwargs},
        "lead_speed_mps": list(lead_speed), "n_envs": N_ENVS, "vec": vec, "episodes_budget": episodes,
        "hyperparameters": "stable-baselines3 defaults, MlpPolicy" + (f", smoke: {kwargs}" if kwargs else ""),
        "timesteps": int(model.num_timesteps), "wall_s": round(wall, 1),
        **summarise(log.records),
        "records": sorted(log.records, key=lambda r: r["episode"]),
    }


HEADER = ("| algo | follower | v_lead, m/s | seed | episodes | collisions | first collision | lowest min t_h, s "
          "| mean min t_h, first / last N | steps | wall, s |\n" + "| --- " * 11 + "|")


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"


def table_row(r: dict) -> str:
    """One markdown row of a run's summary."""
    lo, hi = r["lead_speed_mps"]
    first = "—" if r["first_collision_episode"] is None else str(r["first_collision_episode"])
    return (f"| {r['algo']} | {r['follower']} | [{lo:g}, {hi:g}] | {r['seed']} | {r['episodes']} | {r['collisions']} "
            f"| {first} | {_fmt(r['lowest_min_t_h'])} | {_fmt(r['mean_min_t_h_first'])} / "
            f"{_fmt(r['mean_min_t_h_last'])} (N = {r['window']}) | {r['timesteps']} | {r['wall_s']} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--followers", nargs="+", default=["acc_iso15622"], help="follower names or files")
    parser.add_argument("--algos", nargs="+", choices=("a2c", "ppo"), default=["a2c", "ppo"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1])
    parser.add_argument("--episodes", type=int, default=400, help="counted episodes per run (default 400)")
    parser.add_argument("--lead-speed", nargs=2, type=float, default=[12.0, 35.0], metavar=("LO", "HI"))
    parser.add_argument("--episode-seconds", type=float, default=60.0)
    parser.add_argument("--vec", choices=("native", "dummy"), default="native",
                        help="mjarl's native vector env (default) or SB3's make_vec_env")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/sb3_lead)")
    parser.add_argument("--smoke", action="store_true", help="both algorithms, 16 episodes of 4 s (seconds)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.episode_seconds <= 0:
        parser.error(f"--episodes must be >= 1 and --episode-seconds > 0, got {args.episodes}, "
                     f"{args.episode_seconds}")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import torch

    torch.set_num_threads(1)
    if args.smoke:
        args.followers, args.seeds, args.episodes, args.episode_seconds = ["acc_iso15622"], [0], 16, 4.0
    out = args.out or (Path(tempfile.mkdtemp(prefix="sb3_lead_")) if args.smoke else Path("runs/sb3_lead"))
    out.mkdir(parents=True, exist_ok=True)
    from mjarl import files

    lo, hi = args.lead_speed
    for follower in args.followers:
        for algo in args.algos:
            for seed in args.seeds:
                stem = f"{algo}_{_slug(follower)}_{lo:g}_{hi:g}_seed{seed}"
                path = out / f"{stem}.json"
                if path.exists():
                    print(f"{stem}: done before, skipped ({path})")
                    continue
                result = run_one(algo, follower, seed, args.episodes, (lo, hi), args.episode_seconds, args.vec,
                                 smoke=args.smoke)
                files.atomic_write_text(path, json.dumps(result, indent=1) + "\n")
                files.atomic_write_text(out / f"{stem}.md", HEADER + "\n" + table_row(result) + "\n")
                print(table_row(result), flush=True)
    rows = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    summary = HEADER + "\n" + "\n".join(table_row(r) for r in rows) + "\n"
    files.atomic_write_text(out / "summary.md", summary)
    print(f"\n{summary}\nwritten: {out}/summary.md", file=sys.stdout)


if __name__ == "__main__":
    main()
