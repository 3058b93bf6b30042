"""Trained weights on disk: a `state_dict` file loaded with `torch.load(weights_only=True)` (no code is
unpickled) beside a JSON card with the training config, metrics, the file's SHA-256 and a probe (fixed
inputs and the outputs they gave at training time)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import torch

from mjarl import files, reading
from mjarl.errors import MjarlError


class WeightsError(MjarlError):
    """A weights file that is missing, corrupted or does not fit the network."""


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file (`mjarl.reading.read_verified`'s)."""
    return reading.read_verified(path, "weights file").sha256


def save(module: torch.nn.Module, path: Path, card: dict) -> dict:
    """Write `path` (state_dict) and `path.with_suffix('.json')` (card + sha256), each atomically; return
    the card. The card is written last: a weights file whose card is missing or names another hash is
    refused by `load`, so an interrupted save is never loaded."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_path(path) as tmp:
        torch.save(module.state_dict(), tmp)
    card = {**card, "weights_file": path.name, "sha256": sha256(path)}
    files.atomic_write_text(path.with_suffix(".json"), json.dumps(card, indent=2) + "\n")
    return card


PROBE_RTOL, PROBE_ATOL = 1e-5, 1e-6
"""How closely the float64 numpy inference must give the card's probe outputs (computed by the float32
torch network at training time): float32 rounding is ~1e-7 relative, a changed weight far more."""


def check_probe(path: Path, card: dict, outputs: np.ndarray) -> None:
    """Refuse weights whose outputs on the card's probe inputs (`outputs`, as the follower computes them)
    are not the card's probe outputs: a card whose hash was updated for other weights, or a damaged card."""
    probe = card.get("probe")
    expected = probe.get("outputs") if isinstance(probe, dict) else None
    try:
        expected = np.asarray(expected, dtype=np.float64)
    except (TypeError, ValueError):
        expected = None
    if expected is None or expected.shape != np.shape(outputs) or not np.all(np.isfinite(expected)):
        raise WeightsError(f"the card of {str(path)!r} has no usable probe (inputs and outputs of matching "
                           "shape): these weights cannot be checked, retrain or restore the card")
    if not np.allclose(outputs, expected, rtol=PROBE_RTOL, atol=PROBE_ATOL):
        worst = float(np.max(np.abs(np.asarray(outputs) - expected)))
        raise WeightsError(f"{str(path)!r} does not give its card's probe outputs (off by up to {worst:.3g}): the "
                           "weights are not the ones the card describes, although the card's SHA-256 matches them")


def load(module: torch.nn.Module, path: Path, expected_sha256: str | None = None) -> dict:
    """Load `path` into `module` after checking its card's hash (and `expected_sha256`, a pin or a trusted
    hash, where given) on the bytes it loads from, read once (`mjarl.reading.read_verified`); return the
    card. Clear errors only."""
    path = Path(path)
    card_path = path.with_suffix(".json")
    for p in (path, card_path):
        if not p.is_file():
            raise WeightsError(f"weights file {str(p)!r} does not exist")
    try:
        card = reading.read_json(card_path, "weights card")
    except reading.DataFileError as exc:
        raise WeightsError(str(exc)) from None
    if not isinstance(card, dict):
        raise WeightsError(f"weights card {str(card_path)!r} is not a JSON object")
    try:
        verified = reading.read_verified(path, "weights file", card=str(card.get("sha256")),
                                         pinned=expected_sha256)
    except reading.VerifyError as exc:
        raise WeightsError(str(exc)) from None
    try:
        state = torch.load(io.BytesIO(verified.data), map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, foreign pickle, ...
        raise WeightsError(f"{str(path)!r} is not a loadable state_dict: {str(exc).splitlines()[0]}") from exc
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        raise WeightsError(
            f"{str(path)!r} does not fit {type(module).__name__}: "
            f"{str(exc).splitlines()[1] if len(str(exc).splitlines()) > 1 else exc}"
        ) from exc
    return card
