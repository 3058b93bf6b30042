"""The `mjarl` command line."""

from __future__ import annotations

import argparse
import errno
import json
import shlex
import signal
import sys
from pathlib import Path

import numpy as np

from mjarl import files, interrupts
from mjarl.cli import options
from mjarl.errors import MjarlError
from mjarl.sim.spec import DEFAULT_PHYSICS, LEGACY_PHYSICS, PHYSICS
from mjarl.version import __version__
from mjarl.workers import cpu_count


def _cmd_tasks(args) -> int:
    from mjarl.sim import tasks

    for domain, task in tasks.ALL_TASKS:
        spec = tasks.get_spec(domain, task)
        tags = ",".join(spec.tags)
        print(f"{spec.full_name:<26} agent={spec.agent:<8} tags={tags:<18} {spec.description}")
    return 0


def drive(task: str, seconds: float, seed: int, progress: bool = True,
          follower: str | None = None) -> tuple[dict, dict]:
    """One episode of `task` with the built-in drivers in both seats (the task's follower, by default the
    reference, or `follower`, any name `mjarl.agents.followers.load` takes; the task's scripted lead).

    Returns a summary (friction, start speed, min and mean t_h, min gap, max closing speed, collision and
    its time, simulated seconds) and the episode's trace (`mjarl.trace`).
    """
    import dataclasses

    from tqdm import tqdm

    from mjarl.episodes.arena import Arena, other_driver
    from mjarl.episodes.trace import TraceRecorder
    from mjarl.sim import tasks

    if not (np.isfinite(seconds) and seconds > 0):
        raise MjarlError(f"--seconds must be a positive number, got {seconds}")
    spec = tasks.parse_task(task)
    chosen = {"follower": follower} if follower else {}
    spec = dataclasses.replace(spec, episode_s=min(seconds, spec.episode_s), **chosen)
    arena = Arena(spec, 1, seed=seed)
    # The agent's seat gets the built-in driver of that car too.
    agent = other_driver(dataclasses.replace(spec, agent="follower" if spec.agent == "lead" else "lead"))
    obs = arena.reset()
    agent.reset(np.array([0]), [np.random.default_rng([seed, 7])])
    recorder = TraceRecorder()
    recorder.record(0.0, obs, arena.worlds.sim.qpos)
    collision_t = None
    for k in tqdm(range(1, spec.episode_steps + 1), desc=spec.full_name, unit="step", disable=not progress,
                  leave=False):
        step = arena.step(agent.act(obs))
        obs = step.obs
        recorder.record(k * spec.control_timestep_s, obs, arena.worlds.sim.qpos, step.lead_cmd_mps2[0],
                        step.follower_cmd_mps2[0], step.reward[0])
        if step.terminated[0]:
            collision_t = k * spec.control_timestep_s
            break
        if step.truncated[0]:
            break
    trace = recorder.result()
    after_start = slice(1, None)
    summary = {"task": spec.full_name, "follower": spec.follower, "seed": seed, "friction": trace["friction"],
               "start_speed_mps": float(arena.start_speed_mps[0]), "simulated_s": float(trace["time_s"][-1]),
               "min_headway_s": float(trace["headway_s"][after_start].min()),
               "mean_headway_s": float(trace["headway_s"][after_start].mean()),
               "min_gap_m": float(trace["gap_m"][after_start].min()),
               "max_closing_speed_mps": float(max(0.0, -trace["relative_speed_mps"][after_start].min())),
               "collision": collision_t is not None, "collision_time_s": collision_t}
    return summary, trace


def _check_viewer(args) -> None:
    """Refuse, before anything is simulated, a --rerun viewer URL that nobody listens on and output
    paths (--rerun, --video, --plot) of the wrong type or in a folder that cannot be written."""
    from mjarl.viz import check_output

    target = getattr(args, "rerun", None)
    if isinstance(target, str):
        from mjarl.viz.rerun_log import is_viewer_url, require_viewer

        if is_viewer_url(target):
            require_viewer(target)
        else:
            check_output(target, ".rrd", "a Rerun recording (--rerun)")
    if getattr(args, "video", None):
        check_output(args.video, ".mp4", "a video (--video)")
    if getattr(args, "plot", None):
        check_output(args.plot, ".png", "a plot (--plot)")


def _cmd_drive(args) -> int:
    _check_viewer(args)
    _trust_named(args.follower)
    summary, trace = drive(args.task, args.seconds, args.seed, progress=not args.quiet, follower=args.follower)
    for key, value in summary.items():
        print(f"{key:<22} {value:.3f}" if isinstance(value, float) else f"{key:<22} {value}")
    collision_step = len(trace["time_s"]) - 1 if summary["collision"] else None
    _visualise(args, trace, f"drive {summary['task']} seed {args.seed}", collision_step, None, None)
    return 0


def _visualise(args, trace, title, collision_step, impact_speed, adversary) -> None:
    """Write the --rerun recording and the --video file a command asked for."""
    if getattr(args, "rerun", None):
        from mjarl.viz.rerun_log import is_viewer_url, log_episode

        if is_viewer_url(args.rerun):
            log_episode(trace, connect=args.rerun, title=title, collision_step=collision_step,
                        impact_speed_mps=impact_speed, adversary=adversary)
            print(f"sent to the viewer at {args.rerun}")
        else:
            path = log_episode(trace, args.rerun, title=title, collision_step=collision_step,
                               impact_speed_mps=impact_speed, adversary=adversary)
            print(f"rerun recording: {path} (open with `rerun {path}`, or `rerun --web-viewer {path}` headless)")
    if getattr(args, "plot", None):
        from mjarl.viz.plots import episode_traces

        print(f"plot: {episode_traces(trace, args.plot, title)}")
    if getattr(args, "video", None):
        from mjarl.viz.video import render_video

        info = render_video(trace, args.video, title=title, collision_step=collision_step,
                            slow_motion=args.slow_motion, camera=args.camera)
        print(f"video: {info['path']}, {info['frames']} frames at {info['fps']:.1f} fps, {info['bytes']} bytes "
              f"(render {info['render_fps']:.1f} fps, encode {info['encode_fps']:.1f} fps)")


def _cmd_drive_test(args) -> int:
    from mjarl.testing import drive_test

    if not (isinstance(args.hours, float) and np.isfinite(args.hours) and args.hours > 0):
        raise MjarlError(f"--hours must be a positive number, got {args.hours}")
    options.confirm_duration(args.hours, args.yes, f"--hours {args.hours:g}")
    _trust_named(args.follower)
    result = drive_test.run(args.follower, args.hours, seed=args.seed, worlds=args.worlds,
                            progress=not args.quiet, physics=args.physics)
    import dataclasses

    args.result = {"command": "drive-test", **dataclasses.asdict(result)}
    print(result.table())
    return 0


def _cmd_train_follower(args) -> int:
    import dataclasses
    import json

    if args.kind == "il":
        from mjarl.learn.train_il import ILConfig as Config
        from mjarl.learn.train_il import train
    else:
        from mjarl.learn.train_rl import RLConfig as Config
        from mjarl.learn.train_rl import train
    overrides = {}
    for item in args.set or []:
        key, sep, value = item.partition("=")
        fields = {f.name: f.type for f in dataclasses.fields(Config)}
        if not sep or key not in fields:
            raise MjarlError(f"--set takes KEY=VALUE with KEY one of {sorted(fields)}, got {item!r}")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise MjarlError(f"--set {key}= takes a JSON value (e.g. 5, 0.1, true), got {value!r}") from None
    config = Config(seed=args.seed, **overrides)
    from mjarl.testing.attack import RunInterrupted

    # Training checkpoints atomically as it goes, so a signal may stop it anywhere: the folder resumes from
    # its last checkpoint. SIGTERM is made to stop it as Ctrl-C does.
    received: list[int] = []

    def interrupt(signum: int, frame: object) -> None:
        received.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        card = train(config, args.out, progress=not args.quiet)
    except KeyboardInterrupt:
        raise RunInterrupted(received[-1] if received else signal.SIGINT,
                             "the folder keeps its last checkpoint") from None
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(f"wrote {args.out}/{card['weights_file']} sha256 {card['sha256']}")
    return 0


def _cmd_attack(args) -> int:
    from mjarl.testing.attack import AttackConfig, AttackRun, RunInterrupted, StopSignals

    if args.rerun_every < 0:
        raise MjarlError(f"--rerun-every must be a non-negative integer, got {args.rerun_every}")
    config = options.config_from(AttackConfig, args)
    options.confirm_duration(config.episodes * config.episode_s / 3600.0, args.yes,
                             f"--episodes {config.episodes} of {config.episode_s:g} s")
    with StopSignals() as stop:  # from the start: a signal while the arena is built stops at the first collect
        run = AttackRun(config, args.out, rerun_every=args.rerun_every if args.rerun else None)
        if not run.run(progress=not args.quiet, should_stop=stop):
            assert stop.signum is not None
            raise RunInterrupted(stop.signum, f"checkpoint saved after {run.finished} of {config.episodes} episodes")
    from mjarl.testing.records import headway_text

    rows = run.rows()
    args.result = attack_result(config, run.follower_name, args.out, rows)
    hits = args.result["collision_episodes"]
    print(f"{config.adversary} vs {run.follower_name}: {len(rows)} episodes, {len(hits)} collisions"
          + (f", first in episode {min(hits)}" if hits else "") + headway_text(rows) + _follower_trouble(rows)
          + f"; rows in {args.out}/episodes.csv, cases in {args.out}/cases/")
    return 1 if hits and args.fail_on_collision else 0


def attack_result(config, follower: str, out: str | Path, rows: list[dict]) -> dict:
    """The `--json` object of an attack run (keys in README's "Machine-readable output")."""
    from mjarl.testing.records import lowest_headway

    hits = sorted(int(r["episode"]) for r in rows if r["collision"] == "1")
    lowest, at = lowest_headway(rows)
    cases = Path(out) / "cases"
    return {"command": "attack", "out": str(out), "adversary": config.adversary, "follower": follower,
            "episodes": len(rows), "collisions": len(hits), "collision_episodes": hits,
            "first_collision": hits[0] if hits else None,
            "lowest_min_headway_s": lowest, "lowest_min_headway_episode": at,
            "follower_failures": sum(r.get("follower_failed") == "1" for r in rows),
            "follower_clipped_steps": sum(int(r.get("follower_clipped_steps") or 0) for r in rows),
            "episodes_csv": str(Path(out) / "episodes.csv"),
            "cases": sorted(str(c) for c in cases.glob("episode_*.json")) if cases.is_dir() else []}


def _cmd_gate(args) -> int:
    from mjarl import files
    from mjarl.testing.attack import StopSignals
    from mjarl.testing.gate import GateConfig, run_gate

    config = options.config_from(GateConfig, args, cases=tuple(args.cases or ()))
    if args.junit and not Path(args.junit).resolve().parent.is_dir():
        raise MjarlError(f"--junit {args.junit}: its folder does not exist")
    _trust_named(args.follower)
    with StopSignals() as stop:
        result = run_gate(config, out=args.out, trust=args.trust_follower, progress=not args.quiet, should_stop=stop)
    for check in result.checks:
        print(f"{'FAIL' if check.failure else 'ok  '} {check.name}" + (f": {check.failure}" if check.failure else ""))
    attack = next((c.data for c in result.checks if c.classname.endswith("attack")), None)
    lowest = (f"; attack's lowest min t_h {attack['lowest_min_headway_s']:.3f} s (episode "
              f"{attack['lowest_min_headway_episode']})" if attack and attack["lowest_min_headway_s"] is not None
              else "")
    print(f"gate {args.follower}: {'passed' if result.passed else 'FAILED'}, {result.failures} of "
          f"{len(result.checks)} checks collided{lowest}")
    if args.junit:
        print(f"junit: {files.atomic_write_text(Path(args.junit), result.junit_xml())}")
    args.result = {"command": "gate", **result.as_dict(), "junit": args.junit}
    return 0 if result.passed else 1


def _follower_trouble(rows: list[dict]) -> str:
    """", N follower failures (NaN/inf), M clipped commands" where there were any."""
    failed = sum(r.get("follower_failed") == "1" for r in rows)
    clipped = sum(int(r.get("follower_clipped_steps") or 0) for r in rows)
    text = f", {failed} ended by a follower failure (NaN or inf output)" if failed else ""
    return text + (f", {clipped} follower commands clipped to the task's limits" if clipped else "")


def _cmd_adversaries(args) -> int:
    from mjarl.testing import methods

    for name, text in methods.descriptions().items():
        print(f"{name:<10} {text}")
    return 0


def _cmd_zoo(args) -> int:
    from mjarl.agents import zoo

    for name, text in zoo.describe():
        print(f"{name:<20} {text}")
    return 0


def _cmd_search(args) -> int:
    import json
    from pathlib import Path

    from mjarl.testing.search import SearchConfig, search

    out = Path(args.out) if args.out else None
    frictions = args.friction
    configs = [options.config_from(SearchConfig, args, friction=mu) for mu in frictions]  # all validated first
    if out:
        out.mkdir(parents=True, exist_ok=True)
    summary = []
    for config in configs:
        result = search(config, progress=not args.quiet)
        line = {"friction": config.friction, "min_headway_s": result.best_min_headway_s,
                "collided": result.collided, "best_score_per_iteration": result.best_score_per_iteration,
                "best_profile_mps2": result.best_profile_mps2.tolist()}
        text = f"{config.follower} mu {config.friction:g}: min t_h {result.best_min_headway_s:.3f} s"
        if result.case is not None:
            line["impact_speed_mps"] = result.case.impact_speed_mps
            text += f", COLLISION at step {result.case.collision_step}, impact {result.case.impact_speed_mps:.2f} m/s"
            if out:
                path = result.case.save(out / f"case_mu{config.friction:g}.json")
                text += f" (case: {path})"
        print(text)
        summary.append(line)
    if out:
        fields = {k: v for k, v in vars(args).items() if k not in ("func", "out", "quiet", "command")}
        files.atomic_write_text(out / "search.json", json.dumps({"config": fields, "results": summary}, indent=1))
        from mjarl.viz.plots import search_progress

        lo, hi = args.lead_speed_mps
        title = f"worst-case search: {args.follower}, v_lead in [{lo:g}, {hi:g}] m/s"
        plot = search_progress(summary, args.segment_s, out / "search.png", title=title)
        print(f"summary in {out / 'search.json'}, plot in {plot}")
    return 0


def _trust_named(name: str | None) -> None:
    """A follower file named on this command line is trusted from now on (`mjarl.agents.trust`)."""
    if name:
        from mjarl.agents.followers import trust_named

        trust_named(name)


def _cmd_trust(args) -> int:
    from mjarl.agents import trust

    if args.list:
        for digest, entry in sorted(trust.trusted().items(), key=lambda item: str(item[1].get("path"))):
            print(f"{digest}  {entry.get('path', '')}")
        print(f"({len(trust.trusted())} trusted follower files in {trust.trust_file()})")
        return 0
    if not args.files:
        raise MjarlError("name the follower files to trust (mjarl trust FILE ...), or --list")
    for f in args.files:
        print(f"trusted {trust.add(f)}  {Path(f).resolve()}")
    return 0


def _cmd_replay(args) -> int:
    from mjarl.testing.cases import EXIT_STATUS, Case, replay

    if (args.rerun or args.video or args.plot) and len(args.cases) != 1:
        raise MjarlError("--rerun, --video and --plot take one CASE at a time")
    _check_viewer(args)
    _trust_named(args.follower)
    verdicts: dict = {}
    still_collide, collided, others = [], 0, 0
    replayed: list[dict] = []
    args.result = {"command": "replay", "follower": args.follower, "cases": replayed}
    for path in args.cases:
        case = Case.load(path)
        try:
            result = replay(case, follower=args.follower, trace=bool(args.rerun or args.video or args.plot),
                            trust=args.trust_follower)
        except MjarlError as exc:
            raise MjarlError(f"{path}: {exc}") from None
        still_collide.append(((case.analysis or {}).get("mode"), result.collided))
        replayed.append(_replayed(path, case, result))
        print(f"{path}: {result.summary()}")
        if result.trace is not None:
            adversary = case.adversary if result.own_follower else None
            _visualise(args, result.trace, f"case episode {case.episode} vs {result.follower}",
                       result.collision_step, result.impact_speed_mps, adversary)
        if result.own_follower:
            verdicts[result.verdict] = verdicts.get(result.verdict, 0) + 1
        else:
            others += 1
            collided += result.collided
    args.result["collided"] = sum(r["collided"] for r in replayed)
    args.result["verdicts"] = verdicts
    if others:
        print(f"{args.follower}: {collided}/{others} cases still collide")
        _per_mode(still_collide)
        return 1 if collided else 0
    counts = ", ".join(f"{verdicts[v]} {v}" for v in EXIT_STATUS if v in verdicts)
    print(f"{verdicts.get('bit-exact', 0)}/{len(args.cases)} cases replayed bit for bit ({counts})")
    worst = "diverged" if "diverged" in verdicts else "reproduced" if "reproduced" in verdicts else "bit-exact"
    return EXIT_STATUS[worst]


def _replayed(path: str, case, result) -> dict:
    """One replayed case in `replay --json` (and in `gate`): what was recorded and what the replay found."""
    return {"path": str(path), "episode": case.episode, "follower": result.follower,
            "own_follower": result.own_follower, "collided": result.collided,
            "collision_step": result.collision_step, "recorded_step": result.recorded_step,
            "impact_speed_mps": result.impact_speed_mps,
            "verdict": result.verdict if result.own_follower else None,
            "mode": (case.analysis or {}).get("mode"), "summary": result.summary()}


def _per_mode(still_collide: list[tuple[str | None, bool]]) -> None:
    """The corpus regression by collision mode (`mjarl analyze` names each case's mode)."""
    if not any(mode for mode, _ in still_collide):
        print("(no collision modes: run `mjarl analyze` on these cases to see the regression per mode)")
        return
    tally: dict = {}
    for mode, hit in still_collide:
        n, k = tally.get(mode or "(not analysed)", (0, 0))
        tally[mode or "(not analysed)"] = (n + 1, k + hit)
    print("per collision mode (still collide / cases):")
    for mode, (n, k) in sorted(tally.items(), key=lambda item: -item[1][0]):
        print(f"  {k}/{n}  {mode}")


def _cmd_analyze(args) -> int:
    from mjarl.experiments import modes

    path = modes.analyze(Path(args.path), Path(args.out) if args.out else None, media=not args.no_media,
                         progress=not args.quiet, trust=args.trust_follower, jobs=args.jobs)
    result = json.loads(path.read_text())
    cases = result["cases"]
    at_fault = sum(c["analysis"]["follower_at_fault"] for c in cases)
    avoidable = sum(c["analysis"]["avoidable"] for c in cases)
    print(f"{len(cases)} cases: follower at fault (RSS) in {at_fault}, avoidable by braking at once in {avoidable}")
    reproduced = [c["path"] for c in cases if (c["analysis"].get("replay") or {}).get("verdict") == "reproduced"]
    if reproduced:
        print(f"{len(reproduced)} of them replayed here only `reproduced` (not bit-exact; analysed from the replayed "
              "trajectory, flagged in their analysis's `replay` entry)")
    for d in result.get("diverged", []):
        print(f"not analysed: {d['why']}")
    plaus = [c["analysis"]["plausibility"] for c in cases if c["analysis"].get("plausibility")]
    if plaus:
        print(f"lead plausibility: peak decel {min(p['peak_decel_mps2'] for p in plaus):.1f} to "
              f"{max(p['peak_decel_mps2'] for p in plaus):.1f} m/s^2, log-likelihood "
              f"{min(p['log_likelihood_per_s'] for p in plaus):.1f} to "
              f"{max(p['log_likelihood_per_s'] for p in plaus):.1f} per s (docs/plausibility.md)")
    by_number = {m["mode"]: m for m in result["modes"]}
    order = result.get("modes_by_plausibility") or []
    for m in [by_number[n] for n in order] + [m for m in result["modes"] if m["mode"] not in order]:
        cases_word = "case" if m["cases"] == 1 else "cases"
        print(f"mode {m['mode']} ({m['cases']} {cases_word}, at fault {m['at_fault_share']:.0%}, median impact "
              f"{m['median_impact_speed_mps']:.1f} m/s): {m['name']}")
        best = m.get("most_plausible")
        if best:
            print(f"  most plausible lead ({Path(best['path']).name}): peak decel {best['peak_decel_mps2']:.1f} "
                  f"m/s^2, peak jerk {best['peak_jerk_mps3']:.0f} m/s^3, {best['hard_braking_s']:.1f} s in "
                  f"{best['hard_braking_events']} hard brake(s) beyond 3 m/s^2, log-likelihood "
                  f"{best['log_likelihood_per_s']:.1f} per s ({best['log_likelihood']:.0f} whole)")
    minimized = _minimize_modes(result, path.parent / "minimized", args) if args.minimize else None
    print(f"analysis: {path}")
    args.result = {"command": "analyze", "analysis": str(path), "cases": len(cases), "at_fault": at_fault,
                   "avoidable": avoidable, "reproduced": reproduced, "diverged": result.get("diverged", []),
                   "modes": [{k: m.get(k) for k in ("mode", "name", "cases", "at_fault_share",
                                                    "median_impact_speed_mps", "plausibility_rank",
                                                    "most_plausible")} for m in result["modes"]]}
    if minimized is not None:
        args.result["minimized"] = minimized
    return 1 if result.get("diverged") else 0


def _minimize_modes(result: dict, out: Path, args: argparse.Namespace) -> list[dict]:
    """`mjarl analyze --minimize`: each mode's representative case minimized into `out` (mode_M.min-*.json)."""
    made = []
    for m in result["modes"]:
        print(f"mode {m['mode']}:")
        made.append({"mode": m["mode"], **_minimize_one(m["representative"],
                                                          out / f"mode_{m['mode']}.min-{args.objective}.json", args)})
    return made


def _minimize_one(path: str | Path, out: str | Path | None, args) -> dict:
    """`mjarl minimize` of one case: print the figures, write the case and its plot; its JSON entry."""
    from mjarl.testing import minimize
    from mjarl.testing.cases import Case

    if out is not None and Path(out).suffix != ".json":
        raise MjarlError(f"--out {str(out)!r}: the minimized case is written as a .json file")
    case = Case.load(Path(path))
    try:
        result = minimize.minimize(case, args.objective, args.budget, follower=getattr(args, "follower", None),
                                   trust=args.trust_follower, origin_path=Path(path).resolve())
    except MjarlError as exc:
        raise MjarlError(f"{path}: {exc}") from None
    entry = {"path": str(path), "objective": args.objective, "simulations": result.simulations,
             "before": result.before, "after": result.after, "minimized": None, "plot": None}
    print(f"{path}: {result.summary()}")
    if result.case is not None:
        written, png = minimize.write(result, out or minimize.default_out(path, args.objective))
        entry.update(minimized=str(written), plot=str(png))
        print(f"minimized case: {written} (plot {png})")
    return entry


def _cmd_minimize(args) -> int:
    _trust_named(args.follower)
    entry = _minimize_one(args.case, args.out, args)
    args.result = {"command": "minimize", **entry}
    return 0 if entry["minimized"] else 1


def _cmd_campaign(args) -> int:
    import dataclasses

    from mjarl.experiments.campaign import PRESETS, run_campaign

    config = PRESETS[args.preset]
    speeds = None
    if args.lead_speeds:
        try:
            speeds = tuple(tuple(float(v) for v in item.split("-")) for item in args.lead_speeds)
        except ValueError as exc:
            raise MjarlError(f"--lead-speeds takes ranges like 17-30, got {args.lead_speeds}") from exc
    overrides = {k: v for k, v in (("episodes", args.episodes), ("seeds", args.seeds), ("followers", args.followers),
                                   ("lead_speeds_mps", speeds), ("actor_lr", args.actor_lr),
                                   ("adversaries", args.adversaries), ("physics", args.physics),
                                   ("worlds", args.worlds)) if v is not None}
    if overrides:
        config = dataclasses.replace(config, **overrides)
    from mjarl.experiments.campaign import check_jobs
    from mjarl.testing.attack import StopSignals

    check_jobs(args.jobs)
    if not args.no_report:  # the report comes after the whole campaign: its input is checked first
        hours = args.drive_test_hours
        if not (isinstance(hours, float) and np.isfinite(hours) and hours > 0):
            raise MjarlError(f"--drive-test-hours must be a positive number (or --no-report), got {hours}")
        options.confirm_duration(hours * len(config.followers), args.yes,
                                 f"the report's drive tests of --drive-test-hours {hours:g} per follower")
    cells = config.cells()
    options.confirm_duration(len(cells) * config.episodes * config.episode_s / 3600.0, args.yes,
                             f"a campaign of {len(cells)} runs x {config.episodes} episodes of {config.episode_s:g} s",
                             cores=min(args.jobs or cpu_count(), cpu_count()))
    with StopSignals() as stop:
        results = run_campaign(config, args.out, jobs=args.jobs, ray_address=args.ray, progress=not args.quiet,
                               stop=stop, pack=args.pack)
    for r in results:
        failures = r.get("follower_failures")
        lowest = (f", lowest min t_h {r['lowest_min_headway_s']:.3f} s (episode {r['lowest_min_headway_episode']})"
                  if r.get("lowest_min_headway_s") is not None else "")
        print(f"{r['folder']}: {r['episodes']} episodes, {r['collisions']} collisions, "
              f"first in episode {r['first_collision']}" + lowest
              + (f", {failures} ended by a follower failure (NaN or inf output)" if failures else ""))
    if not args.no_report:
        from mjarl.experiments.report import write_report

        report = write_report(args.out, drive_test_hours=args.drive_test_hours, progress=not args.quiet,
                              trust=True)  # the followers are the ones this command line named
        print(f"report: {report}")
    return 0


def _cmd_power(args) -> int:
    import dataclasses

    from mjarl.experiments.power import PRESETS, run_power, write_power

    config = PRESETS[args.preset]
    speeds = _speed_ranges(args.lead_speeds) if args.lead_speeds else None
    overrides = {k: v for k, v in (("methods", args.methods), ("followers", args.followers), ("seeds", args.seeds),
                                   ("episodes", args.episodes), ("episode_s", args.episode_seconds),
                                   ("lead_speeds_mps", speeds), ("physics", args.physics)) if v is not None}
    if overrides:
        config = dataclasses.replace(config, **overrides)
    if not args.report_only:
        campaign = config.campaign()
        options.confirm_duration(len(campaign.cells()) * config.budget_hours, args.yes,
                                 f"a benchmark of {len(campaign.cells())} runs of up to {config.budget_hours:g} "
                                 "simulated hours", cores=min(args.jobs or cpu_count(), cpu_count()))
    command = "mjarl " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["power"] else f"mjarl power --out {args.out}"
    if args.report_only:
        path = write_power(config, args.out)
    else:
        from mjarl.testing.attack import StopSignals

        with StopSignals() as stop:
            path = run_power(config, args.out, jobs=args.jobs, ray_address=args.ray, progress=not args.quiet,
                             command=command, stop=stop, pack=args.pack)
    from mjarl.experiments.power import lowest_cell_text

    print(path.read_text().split("## Every cell")[0].rstrip())
    summary = json.loads((path.parent / "power.json").read_text())
    print(f"\n{lowest_cell_text(summary['cells'])}")
    print(f"full table: {path}")
    args.result = {"command": "power", "out": str(path.parent), "report": str(path),
                   "power_json": str(path.parent / "power.json"), "cells": summary["cells"],
                   "ranking": summary["ranking"]}
    return 0


def _speed_ranges(items: list[str]) -> tuple[tuple[float, float], ...]:
    try:
        return tuple(tuple(float(v) for v in item.split("-")) for item in items)  # type: ignore[misc]
    except ValueError as exc:
        raise MjarlError(f"--lead-speeds takes ranges like 17-30, got {items}") from exc


def _cmd_report(args) -> int:
    from mjarl.experiments.report import write_report

    print(write_report(args.dir, drive_test_hours=args.drive_test_hours, trust=args.trust_follower))
    return 0


def _cmd_bench(args) -> int:
    from mjarl.experiments import bench

    lines = (bench.grid(args.learners, seconds=args.seconds * 10) if args.grid
             else bench.table(tuple(args.worlds), args.seconds, args.threads))
    for line in lines:
        print(line, flush=True)
    return 0


def _add_pack(p: argparse.ArgumentParser) -> None:
    from mjarl.testing.packing import MAX_PACK

    p.add_argument("--pack", type=int, metavar="N",
                   help=f"runs that share one MuJoCo Batch, stepped together (default {MAX_PACK}; 1: each run alone). "
                        "Run folders are the same either way and resume either way")


def _add_physics(p: argparse.ArgumentParser, default: str | None = DEFAULT_PHYSICS) -> None:
    p.add_argument("--physics", choices=list(PHYSICS), default=default,
                   help=f"physics setting (default {DEFAULT_PHYSICS}: anti-lock brakes, 40 ms steps; "
                        f"{LEGACY_PHYSICS}: locking brakes at 5 ms, as every run before mjarl 0.3)")


def _add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (the run's numbers, README: Machine-readable output); "
                        "everything else goes to stderr")


def _add_yes(p: argparse.ArgumentParser) -> None:
    p.add_argument("--yes", action="store_true",
                   help=f"run even if the estimate exceeds {options.LONG_RUN_HOURS:g} hours of wall-clock time")


def _add_minimize_options(p: argparse.ArgumentParser) -> None:
    from mjarl.testing.minimize import DEFAULT_BUDGET, OBJECTIVES

    p.add_argument("--objective", choices=list(OBJECTIVES), default="peak-decel",
                   help="what least aggressive means: the lead model's likelihood, the peak deceleration or the "
                        "peak jerk of the lead's commands (default peak-decel)")
    p.add_argument("--budget", type=int, default=DEFAULT_BUDGET,
                   help=f"simulations the search may run per case (default {DEFAULT_BUDGET}; the original's check "
                        "included)")


def _add_minimize(sub) -> None:
    p = sub.add_parser("minimize", help="the mildest lead that still crashes a case's follower, at fault, as a case",
                       description="From a case, search for the least aggressive lead (by --objective) that still "
                       "collides with the same follower, at the same friction and start, with the follower at "
                       "fault under RSS, within the task's limits; write it as a new case (it replays bit for bit "
                       "and names its origin) with a plot of both leads. Exit status: 0 a milder case written, 1 "
                       "nothing milder found within the budget, 2 bad input.")
    p.add_argument("case", metavar="CASE", help="a case file")
    p.add_argument("--out", metavar="PATH.json", help="the minimized case (default: beside CASE, "
                   "CASE.min-OBJECTIVE.json; the plot beside it as .png)")
    _add_minimize_options(p)
    p.add_argument("--follower", help="the case's own follower under another name (a moved file, a follower given "
                   "as module:factory); another follower is refused")
    p.add_argument("--trust-follower", action="store_true",
                   help="run the follower the case names even if it is not built in (a module:factory, or a "
                   "file not on your trust list, see mjarl trust): only for files you trust")
    _add_json(p)
    p.set_defaults(func=_cmd_minimize)


# Over 60 lines: the CLI's reference, one subcommand after another; there is no logic to split out.
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="mjarl", description=__doc__)
    parser.add_argument("--version", action="version", version=f"mjarl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("tasks", help="list the tasks as DOMAIN/TASK")
    p.set_defaults(func=_cmd_tasks)
    p = sub.add_parser("drive", help="one episode of a follower (default: the reference) behind a scripted lead")
    p.add_argument("task", metavar="DOMAIN/TASK", help="the task to drive (`mjarl tasks` lists them)")
    p.add_argument("--follower", metavar="NAME", default=None,
                   help="the follower: reference (default), il, rl, a zoo name, a TorchScript file (*.pt) or "
                        "package.module:factory")
    p.add_argument("--seconds", type=float, default=300.0, help="simulated seconds (default: 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of friction, start and lead script")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--rerun", metavar="PATH.rrd|URL", help="save a Rerun recording (or send it to a viewer URL)")
    p.add_argument("--video", metavar="PATH.mp4", help="render an offscreen video (EGL)")
    p.add_argument("--slow-motion", type=float, default=1.0, metavar="FACTOR",
                   help="play the last 2 s before a collision FACTOR times slower in the video (1 to 16)")
    p.add_argument("--camera", choices=["chase", "side", "top"], default="chase", help="the video's view")
    p.add_argument("--plot", metavar="PATH.png", help="plot v, a and t_h of the episode")
    p.set_defaults(func=_cmd_drive)
    p = sub.add_parser("drive-test", help="the paper's scripted driving test (Table IV) of a follower")
    p.add_argument("follower", metavar="FOLLOWER",
                   help="reference, a TorchScript file (*.pt) or package.module:factory")
    from mjarl.testing import drive_test

    p.add_argument("--hours", type=float, default=10.0, help="simulated hours in total (default: the paper's 10)")
    p.add_argument("--seed", type=int, default=options.default_arg(drive_test.run, "seed"),
                   help="seed of the frictions, starts and lead scripts")
    worlds = options.default_arg(drive_test.run, "worlds")
    p.add_argument("--worlds", type=int, default=worlds, help=f"worlds stepped together (default: {worlds})")
    _add_physics(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_json(p)
    _add_yes(p)
    p.set_defaults(func=_cmd_drive_test)
    p = sub.add_parser("train-follower", help="train the IL or RL follower (the shipped weights' recipe)")
    p.add_argument("kind", choices=["il", "rl"], help="imitation learning (il) or reinforcement learning (rl)")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and the initial weights (default: 0)")
    p.add_argument("--out", required=True, help="output folder; rerunning with it resumes")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a recipe field (JSON value), e.g. --set epochs=5; repeatable")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_train_follower)
    p = sub.add_parser("attack", help="an adversary drives the lead against a follower; every collision is a case")
    from mjarl.testing import methods
    from mjarl.testing.attack import AttackConfig

    options.add(p, AttackConfig, "adversary", metavar="|".join(methods.names()))
    options.add(p, AttackConfig, "follower")
    options.add(p, AttackConfig, "lead_speed_mps", "--lead-speed", nargs=2, type=float, metavar=("VMIN", "VMAX"))
    options.add(p, AttackConfig, "episodes")
    options.add(p, AttackConfig, "seed")
    options.add(p, AttackConfig, "worlds")
    options.add(p, AttackConfig, "episode_s", "--episode-seconds")
    options.add(p, AttackConfig, "friction", type=float)
    options.add(p, AttackConfig, "stop_at_first_collision")
    options.add(p, AttackConfig, "checkpoint_every")
    options.add(p, AttackConfig, "actor_lr")
    _add_physics(p)
    p.add_argument("--rerun", action="store_true", help="write DIR/rerun/episode_N.rrd for every collision episode")
    p.add_argument("--rerun-every", type=int, default=0, metavar="K", help="with --rerun, also every K-th episode")
    p.add_argument("--out", required=True, help="run folder; rerunning with it resumes (or, asked for more "
                   "--episodes than it holds, extends)")
    p.add_argument("--fail-on-collision", action="store_true",
                   help="exit with status 1 if the run holds any collision (for CI)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_json(p)
    _add_yes(p)
    p.set_defaults(func=_cmd_attack)
    p = sub.add_parser(
        "gate", help="a CI gate: replay a case corpus against a follower, attack it for a budget; exit 1 on any "
        "collision", description="Replay every case of --cases against FOLLOWER (a collision fails the case), then "
        "attack it for --episodes (any collision fails the attack). Exit status: 0 nothing collided, 1 something "
        "did, 2 bad input. --junit writes JUnit XML: one testcase per case and one for the attack.")
    from mjarl.testing.gate import GateConfig

    p.add_argument("follower", metavar="FOLLOWER", help="the follower under test (as attack's --follower)")
    p.add_argument("--cases", nargs="+", metavar="PATH",
                   help="case files, or folders of them (*.json, searched recursively)")
    options.add(p, GateConfig, "episodes")
    options.add(p, GateConfig, "adversary", metavar="|".join(methods.names()))
    options.add(p, GateConfig, "lead_speed_mps", "--lead-speed", nargs=2, type=float, metavar=("VMIN", "VMAX"))
    options.add(p, GateConfig, "worlds")
    options.add(p, GateConfig, "episode_s", "--episode-seconds")
    options.add(p, GateConfig, "friction", type=float)
    options.add(p, GateConfig, "seed")
    p.add_argument("--junit", metavar="PATH.xml", help="write JUnit XML for the CI system")
    p.add_argument("--out", metavar="DIR", help="keep the attack's run folder (its cases) here; default: a "
                   "temporary folder, removed")
    p.add_argument("--trust-follower", action="store_true",
                   help="run the follower the files name even if it is not built in (a module:factory, or a "
                   "file not on your trust list, see mjarl trust): only for files you trust")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_json(p)
    p.set_defaults(func=_cmd_gate)
    p = sub.add_parser("adversaries", help="list the attack methods, one line each")
    p.set_defaults(func=_cmd_adversaries)
    p = sub.add_parser("zoo", help="list the yardstick followers (weaknesses in docs/zoo.md)")
    p.set_defaults(func=_cmd_zoo)
    p = sub.add_parser("search", help="worst-case lead profiles by the cross-entropy method: a yardstick for the "
                                      "adversary")
    from mjarl.testing.search import SearchConfig

    options.add(p, SearchConfig, "follower")
    options.add(p, SearchConfig, "lead_speed_mps", "--lead-speed", nargs=2, type=float, metavar=("VMIN", "VMAX"))
    p.add_argument("--friction", nargs="+", type=float, default=[0.4, 0.7, 1.0],
                   help="road friction, one search per value (default: 0.4 0.7 1.0)")
    options.add(p, SearchConfig, "start_speed_mps", "--start-speed")
    options.add(p, SearchConfig, "horizon_s", "--horizon")
    options.add(p, SearchConfig, "segment_s", "--segment")
    options.add(p, SearchConfig, "population")
    options.add(p, SearchConfig, "iterations")
    options.add(p, SearchConfig, "seed")
    p.add_argument("--out", help="folder for search.json and a case per collision found")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_search)
    from mjarl.testing.cases import REPRODUCED_IMPACT_MPS, REPRODUCED_WITHIN_S

    p = sub.add_parser(
        "replay", help="re-simulate collision cases (bit-exact check, or against another follower)",
        description="Re-simulate collision cases. With the case's own follower each case gets a verdict: "
        "bit-exact (the same collision, step and state); reproduced (a collision within "
        f"{REPRODUCED_WITHIN_S:g} s of the recorded step and {REPRODUCED_IMPACT_MPS:g} m/s of its impact speed: "
        "the same collision up to float rounding, e.g. on another CPU; the entries of the platform that differ "
        "are named); diverged (no such collision). Exit status: 0 every case bit-exact, 3 some reproduced and "
        "none diverged, 1 some diverged, 2 bad input. With --follower another follower: 0 none still "
        "collides, 1 some do.")
    p.add_argument("cases", nargs="+", metavar="CASE", help="case files (cases/episode_N.json of a run)")
    p.add_argument("--follower", help="replay the lead's actions against this follower instead")
    p.add_argument("--rerun", metavar="PATH.rrd|URL", help="save a Rerun recording of the replay (one CASE)")
    p.add_argument("--video", metavar="PATH.mp4", help="render an offscreen video of the replay (one CASE)")
    p.add_argument("--slow-motion", type=float, default=1.0, metavar="FACTOR",
                   help="play the last 2 s before a collision FACTOR times slower in the video (1 to 16)")
    p.add_argument("--camera", choices=["chase", "side", "top"], default="chase", help="the video's view")
    p.add_argument("--plot", metavar="PATH.png", help="plot v, a and t_h of the replay (one CASE)")
    p.add_argument("--trust-follower", action="store_true",
                   help="run the follower the files name even if it is not built in (a module:factory, or a "
                   "file not on your trust list, see mjarl trust): only for files you trust")
    _add_json(p)
    p.set_defaults(func=_cmd_replay)
    p = sub.add_parser("trust", help="trust follower files, so that cases and configs naming them may run them",
                       description="Add follower files' SHA-256s to your trust list (MJARL_TRUST_FILE, else "
                       "$XDG_CONFIG_HOME/mjarl/trusted.json): a follower file a case or config names runs only if "
                       "you trusted it. Naming a file with --follower trusts it too.")
    p.add_argument("files", nargs="*", metavar="FILE", help="follower files to trust")
    p.add_argument("--list", action="store_true", help="show the trusted SHA-256s and where they were named")
    p.set_defaults(func=_cmd_trust)
    p = sub.add_parser("analyze", help="what each collision means: RSS fault, avoidability, severity, modes")
    p.add_argument("path", metavar="RUN_OR_CAMPAIGN", help="a run or campaign folder, a folder of cases, or a case")
    p.add_argument("--out", metavar="DIR", help="where analysis.json and the modes' media go "
                   "(default: RUN_OR_CAMPAIGN/analysis)")
    p.add_argument("--no-media", action="store_true", help="skip the modes' videos, recordings and plots")
    p.add_argument("--minimize", action="store_true", help="also minimize each mode's representative case "
                   "(mjarl minimize) into OUT/minimized/")
    _add_minimize_options(p)
    p.add_argument("--jobs", type=int, default=1, help="processes analysing cases (each re-simulates its case "
                   "about three times; the result does not depend on it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--trust-follower", action="store_true",
                   help="run the follower the files name even if it is not built in (a module:factory, or a "
                   "file not on your trust list, see mjarl trust): only for files you trust")
    _add_json(p)
    p.set_defaults(func=_cmd_analyze)
    _add_minimize(sub)
    p = sub.add_parser("campaign", help="the paper's grid of attack runs (resumable), then its report")
    p.add_argument("--preset", choices=["quick", "paper"], default="quick",
                   help="quick: minutes on 2 cores (default); paper: 2 followers x 4 ranges x 5 seeds x 2500")
    p.add_argument("--out", default="runs/campaign", help="campaign folder (default: runs/campaign)")
    p.add_argument("--episodes", type=int, help="override episodes per run")
    p.add_argument("--seeds", type=int, nargs="+", help="override the seeds")
    p.add_argument("--followers", nargs="+", help="override the followers")
    p.add_argument("--lead-speeds", nargs="+", metavar="MIN-MAX", help="override the lead speed ranges, e.g. 17-30")
    p.add_argument("--actor-lr", type=float, help="the adversary's actor learning rate (default: Table I's 1e-4)")
    p.add_argument("--adversaries", nargs="+", metavar="METHOD",
                   help="override the attack methods, one run of each per cell (`mjarl adversaries`)")
    p.add_argument("--worlds", type=int, help="parallel episodes inside one run (default: 16)")
    _add_physics(p, default=None)
    p.add_argument("--jobs", type=int, help="parallel workers (default: CPU count)")
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: 'local' starts a local instance, or an address")
    _add_pack(p)
    p.add_argument("--no-report", action="store_true", help="run the grid only, write no report")
    p.add_argument("--drive-test-hours", type=float, default=1.0, help="scripted test length in the report")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_yes(p)
    p.set_defaults(func=_cmd_campaign)
    p = sub.add_parser("power", help="every attack method against every follower: who finds which collision, how fast")
    p.add_argument("--preset", choices=["quick", "full"], default="quick",
                   help="quick: minutes on 2 cores (default); full: 5 methods x 8 followers x 4 ranges x 5 seeds x "
                        "200 episodes of 300 s")
    p.add_argument("--out", default="runs/power", help="benchmark folder; rerunning with it resumes")
    p.add_argument("--methods", nargs="+", metavar="METHOD", help="override the methods (`mjarl adversaries`)")
    p.add_argument("--followers", nargs="+", help="override the followers")
    p.add_argument("--lead-speeds", nargs="+", metavar="MIN-MAX", help="override the speed ranges, e.g. 12-35")
    p.add_argument("--seeds", type=int, nargs="+", help="override the seeds")
    p.add_argument("--episodes", type=int, help="override the budget: episodes per run")
    p.add_argument("--episode-seconds", type=float, help="override the episode length")
    p.add_argument("--jobs", type=int, help="parallel workers (default: CPU count)")
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: 'local' starts a local instance, or an address")
    _add_pack(p)
    _add_physics(p, default=None)
    p.add_argument("--report-only", action="store_true", help="write power.md from the runs so far, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_json(p)
    _add_yes(p)
    p.set_defaults(func=_cmd_power)
    p = sub.add_parser("report", help="tables and figures of a campaign folder (markdown + PNG)")
    p.add_argument("dir", metavar="DIR", help="a campaign folder (`mjarl campaign --out`)")
    p.add_argument("--drive-test-hours", type=float, default=1.0,
                   help="simulated hours of each follower's scripted test, Table IV (default: 1)")
    p.add_argument("--trust-follower", action="store_true",
                   help="run the follower the files name even if it is not built in (a module:factory, or a "
                   "file not on your trust list, see mjarl trust): only for files you trust")
    p.set_defaults(func=_cmd_report)
    p = sub.add_parser("bench", help="control steps/s of each layer of the closed loop, as ratios to physics")
    from mjarl.experiments import bench

    p.add_argument("--worlds", type=int, nargs="+", default=options.default_arg(bench.table, "worlds"),
                   help="batch sizes to measure, one row each")
    p.add_argument("--seconds", type=float, default=options.default_arg(bench.table, "seconds"),
                   help="measuring time per cell")
    p.add_argument("--threads", type=int, default=options.default_arg(bench.table, "nthread"), help="Batch threads")
    p.add_argument("--grid", action="store_true",
                   help="the grid's workload instead (paper runs of 16 worlds): episodes per core-hour alone vs "
                        "packed, measuring for 10x --seconds")
    p.add_argument("--learners", type=int, default=options.default_arg(bench.grid, "learners"),
                   help="runs in the --grid workload (and in its pack)")
    p.set_defaults(func=_cmd_bench)
    return parser


RESUMABLE = ("attack", "campaign", "power", "train-follower")
"""Commands whose folder resumes when the same command is run again."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `mjarl` console script.

    Exit status: 0 done; 2 bad input (`MjarlError`, one line); 1 a file could not be written (disk full,
    read-only, quota: one line naming the file); `replay`: 1 a case diverged, 3 one was only reproduced
    (`mjarl.testing.cases.EXIT_STATUS`); `analyze`: 1 a case diverged (not analysed); 128 + the signal's
    number (130 for SIGINT, 143 for SIGTERM) for a run stopped cleanly, with the command that resumes it,
    and for a signal at any other moment from the first instruction of `import mjarl` on, with one line
    (`mjarl.interrupts`: never a traceback, and never lost where library code swallowed it)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), "")
    with interrupts.start_cli() as early:
        if early is not None:  # came while mjarl imported: nothing has started
            return _stopped(command, early, argv)
        try:
            status = _run(argv)
        except KeyboardInterrupt as exc:
            return _stopped(command, getattr(exc, "signum", None) or interrupts.received() or signal.SIGINT, argv)
        late = interrupts.received()
        if late is not None and status == 0:  # a signal that some library code swallowed
            return _stopped(command, late, argv)
        return status


def _stopped(command: str, signum: int, argv: list[str]) -> int:
    """One line for a command a signal stopped (outside a clean stop of its own); 128 + the signal."""
    name = signal.Signals(signum).name
    again = f"; rerun to resume: {shlex.join(['mjarl', *argv])}" if command in RESUMABLE else ""
    print(f"mjarl{' ' + command if command else ''}: stopped by {name}{again}", file=sys.stderr, flush=True)
    return 128 + signum


def _as_json(args) -> int:
    """Run a command with --json: everything it prints goes to stderr, and stdout gets one JSON object,
    the command's `args.result` with its "exit_status" (README: "Machine-readable output")."""
    import contextlib
    import math

    def finite(value):  # JSON has no inf or NaN: null stands for them
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: finite(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [finite(v) for v in value]
        return value

    with contextlib.redirect_stdout(sys.stderr):
        status = args.func(args)
    print(json.dumps(finite({**getattr(args, "result", {"command": args.command}), "exit_status": status})),
          flush=True)
    return status


def flags_of(parser: argparse.ArgumentParser) -> dict[str, set[str]]:
    """{subcommand: its option strings} of the `mjarl` parser."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {s for a in p._actions for s in a.option_strings} for name, p in sub.choices.items()}


def _foreign_flags(parser: argparse.ArgumentParser, command: str, message: str) -> str:
    """Where an error from library code (shared by several commands) names a flag `command` does not have,
    what to say instead: which commands have it. "" where every flag it names is `command`'s."""
    import re

    flags = flags_of(parser)
    missing = [f for f in dict.fromkeys(re.findall(r"(?<![\w-])--[a-z][a-z-]*", message))
               if f not in flags.get(command, set())]
    notes = []
    for flag in missing:
        owners = sorted(name for name, options in flags.items() if flag in options)
        where = f"a flag of {', '.join('mjarl ' + o for o in owners)}" if owners else "not a flag of mjarl"
        notes.append(f"{flag} is {where}, not of mjarl {command}")
    return f" ({'; '.join(notes)})" if notes else ""


def _run(argv: list[str]) -> int:
    """`main` within its signal handling: the command's own exit status, or the one line of an error."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from mjarl.testing.attack import WRITE_ERRNOS, RunInterrupted

    again = shlex.join(["mjarl", *argv])
    try:
        if getattr(args, "json", False):
            return _as_json(args)
        return args.func(args)
    except MjarlError as exc:  # bad input: one line; anything else is a bug and keeps its traceback
        exc = MjarlError(str(exc) + _foreign_flags(parser, args.command, str(exc)))
        print(f"mjarl {args.command}: error: {exc}", file=sys.stderr)
        if getattr(args, "json", False):
            print(json.dumps({"command": args.command, "exit_status": 2, "error": str(exc)}))
        return 2
    except RunInterrupted as exc:
        name = signal.Signals(exc.signum).name
        print(f"mjarl {args.command}: stopped by {name} ({exc}); resume with: {again}", file=sys.stderr)
        return 128 + exc.signum
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        fix = "free space" if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) else "fix that"
        hint = f"; the folder resumes: {fix}, then rerun {again}" if args.command in RESUMABLE else ""
        print(f"mjarl {args.command}: error: cannot write {exc.filename or 'a file'}: {exc.strerror}{hint}",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
