"""PolicyBundle: a trained policy exported for deployment, loadable without the training code.

A bundle is one ``.npz`` file: the acting MLP's weights and biases as plain arrays (the seed's
"weights and biases to MATLAB" step, in a form any runtime can read), the observation/action
layout with units and limits, normalisation statistics, and the command that produced it. The
forward pass is a few lines of numpy, so rig controllers need neither torch nor dexray's learners.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError

FORMAT = "dexray-policy-bundle/1"


@dataclass
class PolicyBundle:
    layers: list[tuple[np.ndarray, np.ndarray]]  # (W [in, out], b [out]) per layer, ReLU between
    obs_names: list[str]
    action_names: list[str]
    action_low: np.ndarray
    action_high: np.ndarray
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    meta: dict = field(default_factory=dict)  # env id, plant, units, algorithm, command, metrics
    activation: str = "relu"
    output: str = "tanh_mean"  # "tanh_mean": first act_dim outputs → tanh; "tanh": all outputs → tanh

    @classmethod
    def from_torch_actor(cls, state_dict: dict, kind: str, **kwargs) -> PolicyBundle:
        """From a learner's actor ``state_dict`` (TanhGaussianActor or DeterministicActor)."""
        linear = [k[: -len(".weight")] for k in state_dict if k.endswith(".weight")]
        layers = [
            (
                np.asarray(state_dict[f"{name}.weight"]).T.astype(np.float32),
                np.asarray(state_dict[f"{name}.bias"]),
            )
            for name in linear
        ]
        output = {"tanh_gaussian": "tanh_mean", "deterministic": "tanh"}[kind]
        return cls(layers=layers, output=output, **kwargs)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in env units for ``obs [obs_dim]`` or ``[B, obs_dim]``."""
        x = np.asarray(obs, dtype=np.float32)
        if self.obs_mean is not None:
            x = (x - self.obs_mean) / self.obs_std
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        x = np.tanh(x[..., : len(self.action_names)])
        return self.action_low + (x + 1.0) * 0.5 * (self.action_high - self.action_low)

    def controller(self) -> BundleController:
        """This policy behind the shared controller interface (rig controller nodes, the leaderboard)."""
        return BundleController(self)

    @property
    def obs_dim(self) -> int:
        return self.layers[0][0].shape[0]

    def save(self, path: str | Path) -> Path:
        from dexray.cluster.rundir import atomic_path

        arrays = {f"W{i}": w for i, (w, _) in enumerate(self.layers)}
        arrays |= {f"b{i}": b for i, (_, b) in enumerate(self.layers)}
        if self.obs_mean is not None:
            arrays |= {"obs_mean": self.obs_mean, "obs_std": self.obs_std}
        header = {
            "format": FORMAT,
            "n_layers": len(self.layers),
            "obs_names": self.obs_names,
            "action_names": self.action_names,
            "action_low": np.asarray(self.action_low).tolist(),
            "action_high": np.asarray(self.action_high).tolist(),
            "activation": self.activation,
            "output": self.output,
            "meta": self.meta,
        }
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, header=np.asarray(json.dumps(header)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> PolicyBundle:
        """Load and validate; a missing or malformed file is a UserError naming the problem."""
        path = Path(path)
        if not path.is_file():
            raise UserError(f"policy file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(str(z["header"]))
                layers = [(z[f"W{i}"], z[f"b{i}"]) for i in range(header["n_layers"])]
                mean, std = z.get("obs_mean"), z.get("obs_std")
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
            raise UserError(
                f"{path} is not a dexray policy bundle ({exc.__class__.__name__}: {exc})"
            ) from None
        if header.get("format") != FORMAT:
            raise UserError(f"{path}: unsupported policy format {header.get('format')!r} (expected {FORMAT})")
        for (w, b), (w_next, _) in zip(layers, layers[1:]):
            if w.shape[1] != b.shape[0] or w.shape[1] != w_next.shape[0]:
                raise UserError(f"{path}: layer shapes do not chain ({w.shape} → {w_next.shape})")
        return cls(
            layers=layers,
            obs_names=header["obs_names"],
            action_names=header["action_names"],
            action_low=np.asarray(header["action_low"], np.float32),
            action_high=np.asarray(header["action_high"], np.float32),
            obs_mean=mean,
            obs_std=std,
            meta=header["meta"],
            activation=header["activation"],
            output=header["output"],
        )

    def check_layout(self, obs_names: list[str], action_dim: int, what: str = "this env") -> None:
        """Refuse a policy whose observation/action layout does not match the consumer's."""
        if list(self.obs_names) != list(obs_names) or len(self.action_names) != action_dim:
            raise UserError(
                f"policy expects observation {self.obs_names} and {len(self.action_names)} action(s); "
                f"{what} has {list(obs_names)} and {action_dim}"
            )


class BundleController:
    """A PolicyBundle behind the shared controller interface: ``__call__(x [n, 4], target [n]) -> u [n]``.

    The bundle's ``meta['observation']`` names how states become observations (only the pendubot's
    7-D layout exists today), so a rig need not know which env the policy was trained in.
    ``meta['velocity_filter_alpha']`` (a deployment setting) low-passes the measured rates before the
    policy sees them, v̂ ← α·v + (1 − α)·v̂ per call: a policy called faster than it was trained sees the
    sensor noise averaged, as double_pendulum's controllers filter theirs.
    ``meta['lqr_hold']`` (a deployment setting, ``planners.pendubot_control.LQRHold``) hands the filtered
    state to the upright LQR inside its gate: the policy swings up, the LQR catches and holds.
    """

    def __init__(self, bundle: PolicyBundle):
        from dexray.actors.envs.pendubot_dynamics import OBS_NAMES, observation

        kind = bundle.meta.get("observation", "pendubot")
        if kind != "pendubot":
            raise UserError(f"policy observation layout {kind!r} has no state-to-observation mapping here")
        bundle.check_layout(OBS_NAMES, 1, what="the pendubot controller")
        self.bundle, self._observation = bundle, observation
        alpha = bundle.meta.get("velocity_filter_alpha")
        if alpha is not None and not 0.0 < float(alpha) <= 1.0:
            raise UserError(f"velocity_filter_alpha must lie in (0, 1], not {alpha}")
        self.alpha = None if alpha is None else float(alpha)
        self._rates = None
        self.hold = None
        if bundle.meta.get("lqr_hold"):
            from dexray.planners.pendubot_control import LQRHold

            self.hold = LQRHold.from_meta(bundle.meta["lqr_hold"])

    def reset(self, n: int) -> None:
        """Forget the filtered rates and the hold's hand-over state (the MLP keeps nothing between calls)."""
        self._rates = None
        if self.hold is not None:
            self.hold.reset(n)

    def __call__(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        if self.alpha is not None:
            x = np.array(x, dtype=float)
            v = x[..., 2:]
            if self._rates is None or self._rates.shape != v.shape:
                self._rates = v.copy()
            self._rates = self.alpha * v + (1.0 - self.alpha) * self._rates
            x[..., 2:] = self._rates
        u = self.bundle.act(self._observation(x, target))[..., 0]
        if self.hold is not None:
            u = np.reshape(self.hold(x, target, u), np.shape(u))
            u = np.clip(u, self.bundle.action_low[0], self.bundle.action_high[0])
        return u
