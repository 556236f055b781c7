"""An exported policy folder, read for running: ``policy.json`` + ``policy.onnx`` +
``normalizer.json`` (written by ``moim export RUN -o DIR``, :mod:`moim.export.policy`).

``policy.json`` (``format = "moim.deployed_policy"``, ``version = 1``) names everything a
control loop needs: the robot and its joint order, the control period [s], the observation
layout (each entry's name, offset, size, unit and frame), the action layout and how an
action becomes servo targets, the low-pass smoothing, the reference frames ahead the policy
sees, the servo gains it was trained with and the kinematic chain for the site errors.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.deploy.kinematics import Chain
from moim.errors import InputError

FORMAT = "moim.deployed_policy"
VERSION = 1
NORMALIZER_FORMAT = "moim.observation_normalizer"
FILES = ("policy.json", "policy.onnx", "normalizer.json")


@dataclass
class DeployedPolicy:
    """An exported policy, ready to act. Angles [rad], times [s], positions [m] base frame."""

    folder: Path
    meta: dict[str, Any]  # policy.json as read
    mean: np.ndarray  # (N,) float32 observation normaliser
    std: np.ndarray  # (N,) float32
    chain: Chain
    session: Any = field(repr=False)  # onnxruntime.InferenceSession
    _binding: Any = field(default=None, init=False, repr=False)
    _x: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32), init=False, repr=False)
    _y: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32), init=False, repr=False)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.meta["joint_names"])

    @property
    def num_joints(self) -> int:
        return len(self.meta["joint_names"])

    @property
    def control_period(self) -> float:
        """Seconds between two actions (the reference's dt)."""
        return float(self.meta["control_period_s"])

    @property
    def observation_size(self) -> int:
        return int(self.meta["observation"]["size"])

    @property
    def action_size(self) -> int:
        return int(self.meta["action"]["size"])

    @property
    def ctrl_range(self) -> np.ndarray:
        """(J, 2) [rad] servo target range (the joint ranges)."""
        return np.asarray(self.meta["servo"]["ctrl_range_rad"], np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action (A,) of one raw observation (N,): normalised as in
        training, then the network (ONNX). Values in [-1, 1] for tanh policies.

        The network reads and writes two buffers bound to it once (onnxruntime's IO
        binding: half the time of ``session.run`` for a network this small), so one
        DeployedPolicy serves one control loop at a time."""
        if self._binding is None:
            import onnxruntime as ort

            self._x = np.zeros((1, self.observation_size), np.float32)
            self._y = np.zeros((1, self.action_size), np.float32)
            binding = self.session.io_binding()
            binding.bind_ortvalue_input(
                self.meta["onnx"]["input"], ort.OrtValue.ortvalue_from_numpy(self._x)
            )
            binding.bind_ortvalue_output(
                self.meta["onnx"]["output"], ort.OrtValue.ortvalue_from_numpy(self._y)
            )
            self._binding = binding
        np.subtract(obs, self.mean, out=self._x[0], casting="unsafe")
        np.divide(self._x[0], self.std, out=self._x[0])
        self.session.run_with_iobinding(self._binding)
        return self._y[0].copy()


def load_policy(folder: str | Path, threads: int = 1) -> DeployedPolicy:
    """Read an exported policy folder; ``threads``: onnxruntime's intra-op threads (1 for a
    control loop that owns one core). Errors name the file and what is wrong."""
    folder = Path(folder)
    for name in FILES:
        if not (folder / name).is_file():
            raise InputError(
                folder,
                f"not an exported policy folder: {name} is missing (make one with "
                "`moim export RUN -o DIR`)",
            )
    meta = _read_json(folder / "policy.json")
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise InputError(folder / "policy.json", f"expected {FORMAT} version {VERSION}")
    norm = _read_json(folder / "normalizer.json")
    if norm.get("format") != NORMALIZER_FORMAT:
        raise InputError(folder / "normalizer.json", f"expected format {NORMALIZER_FORMAT}")
    n = int(meta["observation"]["size"])
    mean, std = (np.asarray(norm[k], np.float32) for k in ("mean", "std"))
    if mean.shape != (n,) or std.shape != (n,) or not (std > 0).all():
        raise InputError(
            folder / "normalizer.json", f"mean and std must be {n} values each, std > 0"
        )
    try:
        import onnxruntime as ort
    except ModuleNotFoundError:
        raise InputError(
            folder, "running an exported policy needs onnxruntime: pip install 'moim[deploy]'"
        ) from None
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    try:
        session = ort.InferenceSession(
            str(folder / "policy.onnx"), opts, providers=["CPUExecutionProvider"]
        )
    except Exception as e:  # onnxruntime raises its own types for corrupt models
        raise InputError(folder / "policy.onnx", f"onnxruntime cannot load it: {e}") from None
    shape = session.get_inputs()[0].shape
    if list(shape) != [1, n]:
        raise InputError(folder / "policy.onnx", f"input shape {shape}, policy.json says [1, {n}]")
    return DeployedPolicy(folder, meta, mean, std, Chain(meta["kinematics"]), session)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(path, f"unreadable: {e}") from None
