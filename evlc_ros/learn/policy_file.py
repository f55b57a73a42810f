"""Trained Simple Swing policy files: write, validate, load (what policypi calls on a hot swap).

A policy is two files side by side:

    <name>.safetensors   the actor's weights (float32 tensors ``l{k}.weight`` / ``l{k}.bias``;
                         an ensemble of M actors: ``m{j}.l{k}.*``), loaded without executing
                         code
    <name>.json          metadata: format, layout version, mode, network shapes, training seed
                         and command, evaluation result, SHA-256 of the weights file

:func:`load_policy` checks all of it and raises :class:`PolicyError` with the reason on any
mismatch, so a robot keeps its current policy instead of running a wrong one. The loaded policy
runs in numpy (no torch on the robot): ``policy.act(obs, robot_id)`` or
``policy.robot(k).act(obs)`` for one robot, ``policy(obs_dict)`` as a harness policy.

Format version 1 holds one actor. Version 2 adds ``network.members``: M actors of the same
shapes whose turns are averaged (an ensemble of training runs, written by
``evlc_ros.learn.publish RUN RUN ... DEST``); a version-1 reader refuses it by its version.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from evlc_ros.swing.layout import (
    LAYOUT_VERSION,
    N_ROBOTS,
    OBS_SIZE,
    FloatArray,
    Mode,
    obs_size,
    observation_for,
    reads,
)

FORMAT = 'evlc-swing-policy'
FORMAT_VERSION = 2
#: Versions :func:`load_policy` reads; one actor is still written as version 1.
READ_VERSIONS = (1, 2)
#: Input size of the actors this version writes (a policy of an older layout takes fewer).
ACTOR_IN = OBS_SIZE + N_ROBOTS
AGENTS = tuple(f'robot_{k}' for k in range(N_ROBOTS))
F32 = npt.NDArray[np.float32]
Layers = Sequence[tuple[F32, F32]]


class PolicyError(ValueError):
    """A policy file that must not be run, with the reason."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open('rb') as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b''):
            h.update(chunk)
    return h.hexdigest()


def paths_of(path: str | Path) -> tuple[Path, Path]:
    """(weights, metadata) paths for a policy given by either file or by its stem."""
    p = Path(path)
    stem = p.with_suffix('') if p.suffix in ('.json', '.safetensors') else p
    return stem.with_name(stem.name + '.safetensors'), stem.with_name(stem.name + '.json')


def save_policy(
    path: str | Path,
    layers: Layers,
    *,
    mode: Mode | str,
    training: Mapping[str, Any],
    evaluation: Mapping[str, Any] | None = None,
) -> Path:
    """Write a policy of one actor (weights + metadata, format v1); returns the metadata path.

    Args:
        path: stem or either file name.
        layers: (weight (out, in), bias (out,)) per Linear layer, ReLU between, tanh at the end.
        mode: the communication mode it was trained for.
        training: seed, command, config, ... (recorded as given).
        evaluation: evaluation result (e.g. ``EvalResult.summary()`` plus its seeds).
    """
    return save_ensemble(path, [layers], mode=mode, training=training, evaluation=evaluation)


def save_ensemble(
    path: str | Path,
    members: Sequence[Layers],
    *,
    mode: Mode | str,
    training: Mapping[str, Any],
    evaluation: Mapping[str, Any] | None = None,
) -> Path:
    """Write a policy whose turn is the mean of ``members``' turns (format v2 if more than one).

    Args:
        path: stem or either file name.
        members: the actors' layers, as :func:`save_policy` takes them, all of the same shapes.
        mode: the communication mode they were trained for.
        training: how they were made (recorded as given; an ensemble's holds its members').
        evaluation: evaluation result of the ensemble.

    Raises:
        ValueError: no members, or members of different shapes.
    """
    from safetensors.numpy import save_file

    if not members:
        raise ValueError('a policy needs at least one actor')
    shapes = _shapes(members[0])
    if any(_shapes(m) != shapes for m in members):
        raise ValueError('the members of an ensemble must have the same layer shapes')
    weights, meta_path = paths_of(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, F32] = {}
    for j, member in enumerate(members):
        prefix = _prefix(j, len(members))
        for k, (w, b) in enumerate(member):
            tensors[f'{prefix}l{k}.weight'] = np.ascontiguousarray(w, dtype=np.float32)
            tensors[f'{prefix}l{k}.bias'] = np.ascontiguousarray(b, dtype=np.float32)
    save_file(tensors, str(weights))
    weights.chmod(0o644)  # safetensors writes 0600; the file is shipped and shared
    network: dict[str, Any] = {
        'input': 'observation (OBS_SIZE) + one-hot robot id (N_ROBOTS)',
        'input_size': ACTOR_IN,
        'layers': shapes,
        'activation': 'relu',
        'output': 'tanh: turn as a fraction of 30 degrees',
    }
    if len(members) > 1:
        network['members'] = len(members)
        network['output'] += "; the policy's turn is the mean of the members' turns"
    meta = {
        'format': FORMAT,
        'format_version': 1 if len(members) == 1 else FORMAT_VERSION,
        'layout_version': LAYOUT_VERSION,
        'mode': Mode(mode).value,
        'network': network,
        'training': dict(training),
        'evaluation': dict(evaluation or {}),
        'weights_file': weights.name,
        'weights_sha256': _sha256(weights),
    }
    meta_path.write_text(json.dumps(meta, indent=2) + '\n')
    return meta_path


def _shapes(layers: Layers) -> list[list[int]]:
    """[out, in] of each weight, as ``network.layers`` records them."""
    return [[int(w.shape[0]), int(w.shape[1])] for w, _ in layers]


def _prefix(member: int, members: int) -> str:
    """Tensor-name prefix of a member: none for a single actor (format v1's names)."""
    return '' if members == 1 else f'm{member}.'


@dataclass(frozen=True)
class RobotActor:
    """One robot's view of a policy: ``act(obs) -> turn in [-1, 1]``."""

    policy: SwingPolicy
    robot_id: int

    def act(self, obs: FloatArray) -> float:
        """Turn in [-1, 1] (times 30 degrees) for this robot's observation vector."""
        return self.policy.act(obs, self.robot_id)


class SwingPolicy:
    """A validated actor: numpy MLP, ReLU hidden layers, tanh output; or an ensemble of them.

    Args:
        members: the actors' layers (one entry per member; the turn is their mean).
        metadata: the policy file's metadata (``mode`` and ``layout_version`` at least).
        weights_path: where the weights came from, if from a file.
    """

    def __init__(
        self,
        members: Sequence[Layers],
        metadata: Mapping[str, Any],
        weights_path: Path | None = None,
    ) -> None:
        if not members:
            raise ValueError('a policy needs at least one actor')
        self.members = [
            [(w.astype(np.float32), b.astype(np.float32)) for w, b in m] for m in members
        ]
        self.metadata = dict(metadata)
        self.mode = Mode(self.metadata['mode'])
        self.layout_version = int(self.metadata['layout_version'])
        #: The values of an observation this policy reads (its layout's; the newest frames).
        self.obs_size = obs_size(self.layout_version)
        # What evlc_msgs/ActivePolicy reports: the weights file and its checksum.
        self.weights_path = weights_path
        self.sha256 = str(self.metadata.get('weights_sha256', ''))

    @property
    def layers(self) -> list[tuple[F32, F32]]:
        """The first (for a single actor: the only) member's layers."""
        return self.members[0]

    def _forward(self, x: F32) -> F32:
        out = np.zeros((x.shape[0], 1), dtype=np.float32)
        for member in self.members:
            h = x
            for k, (w, b) in enumerate(member):
                h = h @ w.T + b
                if k < len(member) - 1:
                    h = np.maximum(h, 0.0)
            out += np.tanh(h)
        return out / np.float32(len(self.members))

    def act_batch(self, obs: F32, robot_ids: Sequence[int] | npt.NDArray[np.int64]) -> F32:
        """(B, OBS_SIZE) observations, (B,) robot ids -> (B,) turns in [-1, 1].

        A policy of an older layout reads the observation's newest frames (its own layout's
        values); observations of that layout itself are accepted too.
        """
        obs = observation_for(
            np.atleast_2d(np.asarray(obs, dtype=np.float32)), self.layout_version
        )
        ids = np.asarray(robot_ids, dtype=np.int64).reshape(-1)
        if len(ids) != len(obs) or (ids < 0).any() or (ids >= N_ROBOTS).any():
            raise ValueError(f'need one robot id in 0..{N_ROBOTS - 1} per observation')
        x = np.concatenate([obs, np.eye(N_ROBOTS, dtype=np.float32)[ids]], axis=1)
        return self._forward(x)[:, 0]

    def act(self, obs: FloatArray, robot_id: int) -> float:
        """Turn in [-1, 1] (times 30 degrees) of robot ``robot_id`` for its observation.

        Raises:
            ValueError: wrong observation size or non-finite values, robot id out of range.
        """
        o = np.asarray(obs, dtype=np.float32).reshape(-1)
        if o.shape not in {(OBS_SIZE,), (self.obs_size,)}:
            raise ValueError(f'observation must have {OBS_SIZE} values, got {o.shape[0]}')
        if not np.isfinite(o).all():
            raise ValueError('observation has non-finite values')
        return float(self.act_batch(o[None], [robot_id])[0])

    def robot(self, robot_id: int) -> RobotActor:
        """The per-robot actor (what one robot's policypi node runs)."""
        if not 0 <= robot_id < N_ROBOTS:
            raise ValueError(f'robot id must be in 0..{N_ROBOTS - 1}')
        return RobotActor(self, robot_id)

    def __call__(self, obs: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
        """Harness policy: ``{'robot_k': obs}`` -> ``{'robot_k': array([turn])}``."""
        agents = [a for a in AGENTS if a in obs]
        if not agents:
            return {}
        turns = self.act_batch(
            np.stack([obs[a] for a in agents]), [AGENTS.index(a) for a in agents]
        )
        return {a: np.array([t], dtype=np.float32) for a, t in zip(agents, turns, strict=True)}


def _check_shapes(shapes: Any) -> list[list[int]]:
    """``network.layers``, checked to be a non-empty list of [out, in] of positive ints."""
    if not isinstance(shapes, list) or not shapes:
        raise PolicyError('metadata network.layers must be a non-empty list of [out, in]')
    for k, shape in enumerate(shapes):
        if not (
            isinstance(shape, list)
            and len(shape) == 2
            and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
        ):
            raise PolicyError(f'metadata network.layers[{k}] is {shape!r}, not [out, in] > 0')
    return shapes


def _check_layers(
    tensors: Mapping[str, npt.NDArray[Any]],
    shapes: list[list[int]],
    prefix: str,
    width: int,
) -> list[tuple[F32, F32]]:
    layers = []
    for k, shape in enumerate(shapes):
        w, b = tensors[f'{prefix}l{k}.weight'], tensors[f'{prefix}l{k}.bias']
        if list(w.shape) != list(shape) or b.shape != (shape[0],):
            raise PolicyError(
                f'layer {k}: weights {list(w.shape)}/{list(b.shape)} do not match metadata {shape}'
            )
        if w.shape[1] != width:
            raise PolicyError(f'layer {k} takes {w.shape[1]} inputs, previous gives {width}')
        if w.dtype != np.float32 or b.dtype != np.float32:
            raise PolicyError(f'layer {k}: expected float32 tensors, got {w.dtype}/{b.dtype}')
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise PolicyError(f'layer {k} has non-finite weights')
        width = int(w.shape[0])
        layers.append((w, b))
    if width != 1:
        raise PolicyError(f'the network outputs {width} values, a turn is 1')
    return layers


def load_policy(
    path: str | Path,
    expected_mode: Mode | str | None = None,
    expected_layout: int = LAYOUT_VERSION,
) -> SwingPolicy:
    """Load and validate a policy; the only way policypi should load one.

    Args:
        path: the ``.json``, the ``.safetensors`` or their common stem.
        expected_mode: the robot's communication mode; None accepts any.
        expected_layout: the observation layout version the robot builds; a policy of an
            older released layout is accepted, since it reads the newest frames of it.

    Raises:
        PolicyError: missing or unreadable files, wrong format, layout or mode, checksum
            mismatch, corrupt weights or weights that do not match the metadata.
    """
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    weights, meta_path = paths_of(path)
    if not meta_path.is_file():
        raise PolicyError(f'metadata file missing: {meta_path}')
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise PolicyError(f'metadata {meta_path} is not readable JSON: {exc}') from exc
    if not isinstance(meta, dict):
        raise PolicyError(f'metadata {meta_path} is not a JSON object')
    for key in ('training', 'evaluation'):
        if not isinstance(meta.get(key, {}), dict):
            raise PolicyError(f'metadata {meta_path}: {key!r} must be an object')
    version = meta.get('format_version')
    if meta.get('format') != FORMAT or type(version) is not int or version not in READ_VERSIONS:
        raise PolicyError(
            f'{meta_path}: format {meta.get("format")!r} v{version!r}, expected {FORMAT!r} '
            f'v{" or v".join(map(str, READ_VERSIONS))}'
        )
    layout = meta.get('layout_version')
    if not reads(layout, expected_layout):
        raise PolicyError(
            f'{meta_path}: trained for observation layout v{layout}, '
            f'this robot builds v{expected_layout}'
        )
    actor_in = obs_size(layout) + N_ROBOTS
    try:
        mode = Mode(str(meta.get('mode')))
    except ValueError as exc:
        raise PolicyError(f'{meta_path}: unknown mode {meta.get("mode")!r}') from exc
    if expected_mode is not None and mode is not Mode(expected_mode):
        raise PolicyError(
            f'{meta_path}: trained for mode {mode.value!r}, this robot runs '
            f'{Mode(expected_mode).value!r}'
        )
    if meta.get('weights_file') != weights.name:
        raise PolicyError(
            f'{meta_path}: names weights {meta.get("weights_file")!r}, not {weights.name!r}'
        )
    if not weights.is_file():
        raise PolicyError(f'weights file missing: {weights}')
    try:
        digest = _sha256(weights)
    except OSError as exc:
        raise PolicyError(f'weights file {weights} is not readable: {exc}') from exc
    if digest != meta.get('weights_sha256'):
        raise PolicyError(
            f"{weights}: SHA-256 {digest[:12]}... does not match the metadata's "
            f'{str(meta.get("weights_sha256"))[:12]}... (corrupt or replaced file)'
        )
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyError(f'{weights}: not a readable safetensors file: {exc}') from exc
    net = meta.get('network')
    if not isinstance(net, dict) or net.get('input_size') != actor_in:
        raise PolicyError(f'{meta_path}: network input size must be {actor_in} (layout v{layout})')
    n = net.get('members', 1)
    if not isinstance(n, int) or isinstance(n, bool) or n < 1 or (version == 1 and n != 1):
        raise PolicyError(
            f'{meta_path}: network.members is {n!r}: a whole number >= 1, and 1 in format v1'
        )
    shapes: list[list[int]] = _check_shapes(net.get('layers'))
    expected = {
        f'{_prefix(j, n)}l{k}.{p}'
        for j in range(n)
        for k in range(len(shapes))
        for p in ('weight', 'bias')
    }
    if set(tensors) != expected:
        raise PolicyError(
            f'weights hold tensors {sorted(tensors)}, metadata describes {sorted(expected)}'
        )
    members = [_check_layers(tensors, shapes, _prefix(j, n), actor_in) for j in range(n)]
    return SwingPolicy(members, meta, weights)


def describe(policy: SwingPolicy) -> str:
    """One line for logs: mode, layout, shapes, evaluation."""
    ev = policy.metadata.get('evaluation')
    rate = ev.get('rate_mean') if isinstance(ev, dict) else None
    rate_s = f'{100 * rate:.2f} %' if isinstance(rate, float) and math.isfinite(rate) else '?'
    shapes = 'x'.join(str(s[0]) for s in policy.metadata['network']['layers'])
    n = len(policy.members)
    nets = f'mean of {n} x [{shapes}]' if n > 1 else f'[{shapes}]'
    return f'{policy.mode.value} layout v{policy.layout_version} {nets} rate {rate_s}'
