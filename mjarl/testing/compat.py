"""Every reader of an older format, in one place, and the window it supports.

What mjarl still reads, and what it refuses with a message that says why:

| written by | what | here |
| --- | --- | --- |
| 0.1.0 | run cards without `adversary` (the paper's method) | `method_of_card`, `refuse_0_1_folder_...` |
| 0.1.0 | flat checkpoints | `checkpoint_from_0_1` (a run of the paper's method resumes only with its version, below) |
| 0.2 | checkpoints without a SHA-256 (`mjarl-attack-checkpoint/2`) | `mjarl.testing.checkpoint.load` |
| before 0.3 | cards without `physics` (locking brakes at 5 ms) | `mjarl.sim.spec.CARD_ABSENT_MEANS` |
| 0.3 | checkpoints scoring each cycle to its end (`scripted`'s dropped, `strong`'s refused) | `methods.cycles` |
| any | a method's cards without `adversary_version` (its first version) | `Method.version_absent_means` |
| 0.4 | cases without batch geometry (replay alone) | `mjarl.testing.cases` |

Support window: a folder, case or checkpoint of any mjarl from 0.1.0 on is read; where its results were
computed by an algorithm that has changed since (a method's `version`), it is refused, never resumed or
reported as today's. A format dropped from this table must get a release note.
"""

from __future__ import annotations

from pathlib import Path

from mjarl import files
from mjarl.errors import ConfigError
from mjarl.testing import methods


def method_of_card(card: dict) -> str:
    """The attack method of a run card: its `adversary`, or the paper's method for a card of mjarl 0.1.0,
    which had no other."""
    return card.get("adversary", methods.reference().name)


def refuse_0_1_folder_for_another_method(out: Path, adversary: str) -> None:
    """A clear error, before anything is written, for resuming an mjarl 0.1.0 run folder (always a run of
    the paper's method, its card without `adversary`) with another method."""
    reference = methods.reference().name
    card = Path(out) / "config.json"
    if adversary == reference or not card.is_file():
        return
    try:
        old = files.read_card(card)
    except files.RunFolderError:
        return  # files.claim says what is wrong with it
    if isinstance(old, dict) and old.get("kind") == "attack" and "adversary" not in old:
        raise ConfigError(
            f"{out} holds a `{reference}` run (written by mjarl 0.1.0, the Table I A2C): "
            f"resume it with --adversary {reference}, or use a new folder"
        )


def checkpoint_from_0_1(state: dict) -> dict:
    """A checkpoint written by mjarl 0.1.0 (a run of the paper's method, one flat dict) in today's layout."""
    try:
        return {
            "arena": {
                "physics": state["physics"],
                "pair_friction": state["pair_friction"],
                "dof_frictionloss": state["dof_frictionloss"],
                "episode_step": state["episode_step"],
                "obs": state["arena_obs"],
                "episode_rngs": state["episode_rngs"],
                "driver_rngs": state["driver_rngs"],
                "driver": state["follower"],
            },
            "adversary": {k: state[k] for k in ("agent", "lstm", "agent_obs", "agent_starts")},
            "recorder": {
                **{
                    k: state[k]
                    for k in (
                        "start_state",
                        "lead_actions",
                        "adversary_mu",
                        "adversary_sigma",
                        "acc",
                        "episode_index",
                        "started",
                        "closing",
                    )
                },
                "has_intent": True,
            },
            "finished": state["finished"],
            "updates": state["updates"],
            "cases": state["cases"],
        }
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"an unknown format (missing {exc})") from exc
