"""Checkpoint files: atomic writes, ``torch.load(weights_only=True)``, clear errors.

A warphop checkpoint is rsl-rl-lib's dict (``actor_state_dict``, ``critic_state_dict``,
``optimizer_state_dict``, ``iter``, ``infos``) plus a ``warphop`` entry: the resolved train and env
configs, the next iteration, and the RNG states (torch's global generator and the env's), so a
resumed run continues the same random streams.
"""

from __future__ import annotations

import os
import pathlib

import torch

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint"]

FORMAT = "warphop-ppo-1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the problem."""


def save_checkpoint(path, payload: dict) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path, map_location="cpu") -> dict:
    """Load a warphop checkpoint with ``weights_only=True``; raise :class:`CheckpointError` if the file
    is missing, corrupt, not a torch file, or not a warphop PPO checkpoint."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such checkpoint file")
    try:
        d = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file (pickle, zip, unpickler)
        raise CheckpointError(
            f"{p}: not a loadable torch checkpoint ({type(exc).__name__}: " f"{str(exc).splitlines()[0][:200]})"
        ) from None
    if not isinstance(d, dict) or "actor_state_dict" not in d:
        raise CheckpointError(f"{p}: not an rsl-rl/warphop PPO checkpoint (no 'actor_state_dict')")
    meta = d.get("warphop")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{p}: not a warphop checkpoint (missing 'warphop' entry with format {FORMAT!r})")
    for key in ("train_cfg", "env_cfg"):
        if not isinstance(meta.get(key), dict):
            raise CheckpointError(f"{p}: warphop entry lacks {key!r}")
    return d
