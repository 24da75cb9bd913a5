"""Trained policies as controllers: ``ppo:CHECKPOINT.pt`` (torch) and ``onnx:POLICY.onnx``.

Both build the same 37-d observation the env does (``warphop.observation.observe``: simulator
truth plus N(0, std^2) noise, the five previous actor actions) and map the deterministic actor
output a to u_target = clip(0.5 a + 0.5, 0, 1) (paper eq. 5).
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

from warphop.controllers import Controller, ControllerSpecError
from warphop.observation import HISTORY, OBS_DIM, observe
from warphop.rl.checkpoint import CheckpointError, load_checkpoint

__all__ = ["load_actor", "PolicyController", "ppo_controller_from_spec", "onnx_controller_from_spec", "default_policy_path"]


def default_policy_path() -> pathlib.Path:
    """The shipped policy (assets/policy/ppo_hopper.pt)."""
    from importlib import resources

    return pathlib.Path(str(resources.files("warphop.assets") / "policy" / "ppo_hopper.pt"))


def load_actor(path, device="cpu") -> tuple[torch.nn.Module, dict]:
    """(deterministic actor module mapping (B, 37) -> (B, 4), the checkpoint's warphop metadata)."""
    actor, meta = load_actor_model(path, device)
    return actor.as_jit().to(device).eval(), meta


def load_actor_model(path, device="cpu"):
    """(rsl-rl ``MLPModel`` actor with the checkpoint's weights, warphop metadata)."""
    from rsl_rl.models import MLPModel

    d = load_checkpoint(path, map_location=device)
    meta = d["warphop"]
    tc = meta["train_cfg"]
    obs = TensorDict({"policy": torch.zeros(1, OBS_DIM)}, batch_size=[1])
    actor = MLPModel(
        obs,
        {"actor": ["policy"]},
        "actor",
        4,
        hidden_dims=list(tc["actor_hidden"]),
        activation="elu",
        obs_normalization=bool(tc["obs_normalization"]),
        distribution_cfg={"class_name": "GaussianDistribution", "init_std": tc["init_noise_std"]},
    )
    try:
        actor.load_state_dict(d["actor_state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(
            f"{path}: actor weights do not match the recorded architecture " f"{tc['actor_hidden']} ({str(exc).splitlines()[0]})"
        ) from None
    actor.eval()
    return actor, meta


class PolicyController(Controller):
    """Runs a deterministic policy ``fn`` ((N, 37) float32 numpy/torch -> (N, 4)) at the control rate."""

    def __init__(self, fn, name: str, obs_noise_std: float = 0.01, seed: int = 0):
        self.fn, self.name = fn, name
        self.obs_noise_std, self.seed = float(obs_noise_std), int(seed)

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        n, d = sim.num_envs, sim.device
        self.hist = torch.zeros(n, 4 * HISTORY)
        self._hist_wp = wp.from_torch(self.hist) if str(d) == "cpu" else None
        self.obs = wp.zeros((n, OBS_DIM), dtype=float, device=d)
        tgt = self.target if self.target is not None else np.tile([0.0, 0.0, 1.3], (n, 1))
        self._target = wp.array(np.asarray(tgt, np.float32).reshape(n, 3), dtype=wp.vec3, device=d)
        self._step = 0
        self.last_obs = None

    def compute_from_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions (N, 4) in [-1, 1] for observations (N, 37); updates the action history."""
        with torch.no_grad():
            a = torch.as_tensor(self.fn(obs)).float().clamp(-1.0, 1.0)
        if not torch.isfinite(a).all():
            bad = torch.nonzero(~torch.isfinite(a).all(1)).flatten()[:10].tolist()
            raise ValueError(f"{self.name}: non-finite actions in environments {bad}")
        self.hist[:, :-4] = self.hist[:, 4:].clone()
        self.hist[:, -4:] = a
        return a

    def compute(self, sim, state, t, control) -> None:
        hist = self._hist_wp if self._hist_wp is not None else wp.from_torch(self.hist.to(wp.device_to_torch(sim.device)))
        self._step += 1
        observe(
            state.body_p,
            state.body_v,
            state.body_q,
            state.body_w,
            state.leg_q,
            state.leg_qd,
            state.contact,
            self._target,
            hist,
            self.obs,
            self.obs_noise_std,
            (self.seed * 1_000_003 + self._step) & 0x7FFFFFFF,
        )
        obs = wp.to_torch(self.obs).cpu()
        self.last_obs = obs
        a = self.compute_from_obs(obs)
        u = (0.5 * a + 0.5).clamp(0.0, 1.0)
        wp.to_torch(control.u_target).copy_(u.to(wp.device_to_torch(sim.device)))


def _path(spec: str, kind: str) -> pathlib.Path:
    if not spec:
        if kind == "ppo":
            return default_policy_path()
        return default_policy_path().with_suffix(".onnx")
    return pathlib.Path(spec)


def ppo_controller_from_spec(spec: str, obs_noise_std: float = 0.01, seed: int = 0) -> PolicyController:
    """``ppo:PATH`` (``ppo`` alone: the shipped policy)."""
    p = _path(spec, "ppo")
    try:
        actor, _ = load_actor(p)
    except CheckpointError as exc:
        raise ControllerSpecError(f"--controller ppo:{spec}: {exc}") from None
    return PolicyController(lambda o: actor(torch.as_tensor(o, dtype=torch.float32)), f"ppo:{p.name}", obs_noise_std, seed)


def onnx_controller_from_spec(spec: str, obs_noise_std: float = 0.01, seed: int = 0) -> PolicyController:
    """``onnx:PATH`` (``onnx`` alone: the shipped ONNX export); runs with onnxruntime on the CPU."""
    import onnxruntime as ort

    p = _path(spec, "onnx")
    if not p.is_file():
        raise ControllerSpecError(f"--controller onnx:{spec}: {p}: no such file")
    try:
        sess = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
    except Exception as exc:
        raise ControllerSpecError(f"--controller onnx:{spec}: {p}: not a loadable ONNX model ({exc})") from None
    inp = sess.get_inputs()[0]
    if list(inp.shape)[-1] != OBS_DIM:
        raise ControllerSpecError(
            f"--controller onnx:{spec}: {p}: input {inp.name} has shape {inp.shape}, " f"expected (N, {OBS_DIM})"
        )
    sidecar = p.with_suffix(".json")
    if sidecar.is_file():
        layout = json.loads(sidecar.read_text()).get("observation", {})
        if layout and layout.get("dim") != OBS_DIM:
            raise ControllerSpecError(f"{sidecar}: observation dim {layout.get('dim')} != {OBS_DIM}")

    def fn(o):
        x = np.ascontiguousarray(np.asarray(o, np.float32))
        return torch.from_numpy(sess.run(None, {inp.name: x})[0])

    return PolicyController(fn, f"onnx:{p.name}", obs_noise_std, seed)
