"""``export-onnx``: the actor as ONNX plus a JSON sidecar that says how to feed it."""

from __future__ import annotations

import hashlib
import json
import pathlib

import torch

from warphop.observation import OBS_DIM, OBS_LAYOUT
from warphop.rl.policy import load_actor_model

__all__ = ["export_onnx", "sidecar", "resolved_actuation"]


def resolved_actuation(env_cfg: dict) -> dict:
    """The actuation numbers (``warphop.env.ACTUATION_FIELDS``) a checkpoint's ``env_cfg`` trained with:
    its explicit values, and for any None (= "from the asset") the value of the asset it names
    (``env_cfg["asset"]``, the shipped one when None)."""
    from warphop.env import ACTUATION_FIELDS

    given = {k: env_cfg.get(k) for k in ACTUATION_FIELDS}
    if all(v is not None for v in given.values()):
        return given
    from warphop.asset import load_asset

    return load_asset(env_cfg.get("asset")).actuation.replace(**given).as_dict()


def sidecar(meta: dict, checkpoint: pathlib.Path) -> dict:
    """What a deployment needs besides the weights: layout, frames, scaling, timing."""
    env = meta["env_cfg"]
    act = resolved_actuation(env)
    return {
        "format": "warphop-onnx-1",
        "inputs": {"obs": [None, OBS_DIM]},
        "outputs": {"actions": [None, 4]},
        "observation": {
            "dim": OBS_DIM,
            "layout": {k: {"slice": [a, b], "meaning": m} for k, (a, b, m) in OBS_LAYOUT.items()},
            "frames": "lin_vel_b, ang_vel_b and target_rel_b in the body frame (R^T of world vectors); "
            "z world height of the COM; world is Z up, metres",
            "quaternion_order": "wxyz (scalar first), body to world",
            "normalisation": "inside the model (empirical mean/std learned in training)",
            "training_noise_std": env["obs_noise_std"],
        },
        "action": {
            "range": [-1.0, 1.0],
            "scaling": "u_target = clip(0.5 * a + 0.5, 0, 1); PWM = 1000 * u_target (paper eq. 5)",
            "motor_order": "M1..M4 of the asset (warphop:motorIndex)",
        },
        "timing": {
            "control_dt_s": 0.01,
            "assumed_delay_steps": act["nominal_delay"],
            "assumed_motor_tau_s": act["nominal_motor_tau"],
            "trained_delay_range_steps": list(act["delay_range"]),
            "trained_motor_tau_range_s": list(act["motor_tau_range"]),
        },
        "source": {
            "checkpoint": checkpoint.name,
            "sha256": hashlib.sha256(checkpoint.read_bytes()).hexdigest(),
            "preset": meta["train_cfg"]["preset"],
            "seed": meta["train_cfg"]["seed"],
            "variant": meta["train_cfg"]["variant"],
        },
    }


def export_onnx(checkpoint, out) -> pathlib.Path:
    """Write ``out`` (.onnx) and ``out`` with .json (the sidecar); returns the ONNX path."""
    checkpoint, out = pathlib.Path(checkpoint), pathlib.Path(out)
    actor, meta = load_actor_model(checkpoint)
    model = actor.as_onnx(verbose=False).to("cpu").eval()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.onnx.export(
        model,
        model.get_dummy_inputs(),
        str(tmp),
        export_params=True,
        opset_version=18,
        input_names=model.input_names,
        output_names=model.output_names,
        dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
        dynamo=False,
    )
    tmp.replace(out)
    out.with_suffix(".json").write_text(json.dumps(sidecar(meta, checkpoint), indent=2))
    return out
