"""EvoStick's controller (SPEC §4): a feed-forward network with 25 inputs, 2 outputs, no hidden layer.

Shapes::

    obs       (B, N, 22)   SPEC §1 order (see ``swarm_envs.observation``)
    inputs    (B, N, 25)   ``network_inputs(obs)``, order below
    weights   (B, 25, 2)   one network per arena
    actions   (B, N, 2)    in [-1, 1], (left, right) as fractions of 0.12 m/s

Inputs, in this order (index: value):

    0-7    the 8 proximity readings
    8-15   the 8 light readings
    16-18  the 3 ground readings (after the window: 0 black, 0.5 grey, 1 white)
    19     1 - 2 / (1 + exp(n)), n = the number of neighbours heard
    20-23  max(0, V' . u_k), u_k the unit vectors at 45, 135, 225, 315 degrees, V' the attraction
           vector V rescaled to length 2 / (1 + exp(-|V|)) - 1
    24     bias, 1

Weight order: ``weights[2 * i + j]`` connects input i to output j (j = 0 left wheel, 1 right wheel),
i.e. the flat tuple is the row-major form of a (25, 2) matrix. Each output is
sigmoid(4.924273 * x), x = sum_i input_i * weight_ij, mapped linearly from [0, 1] to [-1, 1].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from designers.base import Actions, Observations, check_json_keys, check_observations, check_reset, register_family
from swarm_envs.errors import ControllerError
from swarm_envs.observation import ATTRACTION, GROUND, LIGHT, NEIGHBOURS, OBS_SIZE, PROXIMITY

N_INPUTS = 25
N_OUTPUTS = 2
N_WEIGHTS = N_INPUTS * N_OUTPUTS
WEIGHT_BOUND = 5.0  # weights live in [-5, 5]
SIGMOID_GAIN = 4.924273  # the e-puck network's output gain (SPEC §4)

# Directions of the four attraction inputs: 45, 135, 225, 315 degrees, (4, 2).
_RAB_ANGLES = np.radians([45.0, 135.0, 225.0, 315.0])
RAB_DIRECTIONS = np.stack([np.cos(_RAB_ANGLES), np.sin(_RAB_ANGLES)], -1)


@dataclass(frozen=True)
class Network:
    """One network as plain data: 50 weights, row-major (25 inputs x 2 outputs), each in [-5, 5]."""

    weights: tuple[float, ...]
    family: ClassVar[str] = "network"

    def __post_init__(self) -> None:
        # Store plain floats in a tuple whatever came in (list, numpy floats): hashable, JSON-ready.
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        _check_weights(self.weights, "Network")

    @classmethod
    def zeros(cls) -> Network:
        """The network whose wheels never turn (every output sigmoid(0) -> 0)."""
        return cls((0.0,) * N_WEIGHTS)

    @classmethod
    def from_array(cls, weights: np.ndarray, *, clip: bool = True) -> Network:
        """A network from 50 weights or a (25, 2) matrix; ``clip`` brings them into [-5, 5] first."""
        w = np.asarray(weights, dtype=float).reshape(-1)
        if clip:
            w = np.clip(w, -WEIGHT_BOUND, WEIGHT_BOUND)
        return cls(tuple(float(x) for x in w))

    @property
    def matrix(self) -> np.ndarray:
        """The weights as a (25, 2) array: row = input, column = output (left, right)."""
        return np.asarray(self.weights, dtype=float).reshape(N_INPUTS, N_OUTPUTS)

    def to_json(self) -> dict[str, Any]:
        return {"weights": list(self.weights)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Network:
        """Inverse of ``to_json``; raises ControllerError naming the field and the rule broken."""
        check_json_keys(data, ["weights"], "a network controller")
        if "weights" not in data:
            raise ControllerError(
                f"A network controller needs 'weights': a list of {N_WEIGHTS} numbers in "
                f"[-{WEIGHT_BOUND:g}, {WEIGHT_BOUND:g}]."
            )
        weights = data["weights"]
        if not isinstance(weights, (list, tuple)):
            raise ControllerError(
                f"'weights' of a network controller must be a list of {N_WEIGHTS} numbers, "
                f"got {type(weights).__name__}."
            )
        for i, w in enumerate(weights):
            # bool is an int in Python; a true/false in a weight list is a mistake, not a number.
            if isinstance(w, bool) or not isinstance(w, (int, float)):
                raise ControllerError(f"'weights'[{i}] of a network controller must be a number, got {w!r}.")
        return cls(tuple(float(w) for w in weights))


def _check_weights(weights: Sequence[float], source: str) -> None:
    if len(weights) != N_WEIGHTS:
        raise ControllerError(
            f"{source}: 'weights' must hold exactly {N_WEIGHTS} numbers ({N_INPUTS} inputs x {N_OUTPUTS} "
            f"outputs, row-major), got {len(weights)}."
        )
    for i, w in enumerate(weights):
        if not math.isfinite(w):
            raise ControllerError(f"{source}: 'weights'[{i}] must be a finite number, got {w!r}.")
        if not -WEIGHT_BOUND <= w <= WEIGHT_BOUND:
            raise ControllerError(
                f"{source}: 'weights'[{i}] must be in [-{WEIGHT_BOUND:g}, {WEIGHT_BOUND:g}], got {w!r}. "
                "Clip it, or build the network with Network.from_array(weights, clip=True)."
            )


def network_inputs(obs: Observations) -> np.ndarray:
    """The 25 network inputs (..., 25) of observations (..., 22), in the order of the module docs."""
    obs = np.asarray(obs, dtype=float)
    if obs.shape[-1:] != (OBS_SIZE,):
        raise ValueError(f"network_inputs expects observations of shape (..., {OBS_SIZE}), got {obs.shape}.")
    # 1 - 2 / (1 + exp(n)) is tanh(n / 2); tanh does not overflow for large n.
    neighbours = np.tanh(obs[..., NEIGHBOURS] / 2.0)
    v = obs[..., ATTRACTION]
    length = np.hypot(v[..., 0], v[..., 1])
    # Rescale V to length 2 / (1 + exp(-|V|)) - 1 = tanh(|V| / 2); the zero vector stays zero.
    scale = np.divide(np.tanh(length / 2.0), length, out=np.zeros_like(length), where=length > 0)
    attraction = np.maximum(0.0, (v * scale[..., None]) @ RAB_DIRECTIONS.T)  # (..., 4)
    return np.concatenate(
        [
            obs[..., PROXIMITY],
            obs[..., LIGHT],
            obs[..., GROUND],
            neighbours[..., None],
            attraction,
            np.ones(obs.shape[:-1] + (1,)),
        ],
        axis=-1,
    )


def outputs_to_actions(x: np.ndarray) -> np.ndarray:
    """Wheel fractions in [-1, 1] from the output neurons' sums x: 2 * sigmoid(4.924273 x) - 1."""
    # 2 * sigmoid(z) - 1 == tanh(z / 2), computed without overflow.
    return np.tanh(SIGMOID_GAIN * np.asarray(x) / 2.0)


class NetworkPolicy:
    """Runs ``specs[b]`` in arena b, for all arenas and robots at once (one batched matmul a step).

    Networks are stateless; ``reset`` only records the swarm size so ``act`` can check shapes.
    """

    def __init__(self, specs: Sequence[Network]) -> None:
        if len(specs) == 0:
            raise ControllerError("NetworkPolicy needs at least one network (one per arena).")
        for s in specs:
            if not isinstance(s, Network):
                raise ControllerError(f"NetworkPolicy runs Network specs only, got {type(s).__name__}.")
        self.specs = list(specs)
        self.weights = np.asarray([s.weights for s in specs], dtype=float).reshape(-1, N_INPUTS, N_OUTPUTS)
        self.n_robots: int | None = None

    def reset(self, n_robots: int, seeds: Sequence[int]) -> None:
        check_reset(seeds, len(self.specs))
        self.n_robots = int(n_robots)

    def act(self, obs: Observations) -> Actions:
        obs = np.asarray(obs)
        check_observations(obs, len(self.specs), self.n_robots)
        # (B, N, 25) @ (B, 25, 2) -> (B, N, 2): every arena's network applied to all its robots at once.
        x = np.matmul(network_inputs(obs), self.weights)
        return outputs_to_actions(x).astype(np.float32)


register_family("network", Network.from_json, NetworkPolicy)
