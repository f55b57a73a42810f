"""Training configuration: YAML, flags, validation, and the shipped config files."""

from __future__ import annotations

from pathlib import Path

import pytest

from evlc_ros.learn.config import TrainConfig, parse_config
from evlc_ros.learn.train import env_config

ROOT = Path(__file__).resolve().parents[2]


def test_yaml_round_trip_and_flag_precedence(tmp_path: Path) -> None:
    cfg = TrainConfig(mode='radio', seed=4, batch=64, out=str(tmp_path / 'r'))
    path = tmp_path / 'c.yaml'
    cfg.save_yaml(path)
    assert TrainConfig.from_yaml(path) == cfg
    got = parse_config(['--config', str(path), '--seed', '9', '--tensorboard', 'false'])
    assert (got.mode, got.seed, got.batch, got.tensorboard) == ('radio', 9, 64, False)
    assert parse_config(['--lr-actor', '0.01']).lr_actor == 0.01


def test_refuses_bad_values(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match='unknown training options: lr'):
        TrainConfig.from_dict({'lr': 1.0})
    with pytest.raises(ValueError, match='critic'):
        TrainConfig(critic='transformer')
    with pytest.raises(ValueError, match='credit'):
        TrainConfig(credit='shapley')
    assert env_config(TrainConfig(credit='difference')).credit == 'difference'
    with pytest.raises(ValueError, match='multiples of envs'):
        TrainConfig(envs=8, eval_every=100)
    with pytest.raises(ValueError, match='gamma'):
        TrainConfig(gamma=1.0)
    with pytest.raises(ValueError, match='smoke-signals'):
        TrainConfig(mode='smoke-signals')
    bad = tmp_path / 'list.yaml'
    bad.write_text('- 1\n')
    with pytest.raises(ValueError, match='mapping'):
        TrainConfig.from_yaml(bad)


@pytest.mark.parametrize(
    ('text', 'why'),
    [
        ('episodes: abc', "episodes must be int, got 'abc'"),
        ('episodes:', 'episodes must be int, got None'),
        ('episodes: true', 'episodes must be int, got True'),
        ('gamma: x', "gamma must be float, got 'x'"),
        ('lr_actor: .nan', 'lr_actor must be finite'),
        ('tensorboard: 1', 'tensorboard must be bool'),
        ('eval_every: 0', 'eval_every must be >= 1'),
        ('episodes: [1', 'not YAML'),
    ],
)
def test_a_yaml_of_wrong_types_is_a_value_error(tmp_path: Path, text: str, why: str) -> None:
    # evlc-train reports a ValueError in one line; a TypeError deep in training was a traceback
    path = tmp_path / 'c.yaml'
    path.write_text(text + '\n')
    with pytest.raises(ValueError, match=why):
        TrainConfig.from_yaml(path)
    assert TrainConfig(lr_actor=1).lr_actor == 1.0  # an int where a float goes is fine
    assert isinstance(TrainConfig(lr_actor=1).lr_actor, float)


@pytest.mark.parametrize('path', sorted((ROOT / 'config' / 'train').glob('*.yaml')), ids=str)
def test_shipped_configs_load(path: Path) -> None:
    cfg = TrainConfig.from_yaml(path)
    assert Path(cfg.out).name == path.stem or path.stem == 'smoke'
    if path.stem.startswith('ablation'):
        assert cfg.mode == 'event-vlc'
    elif path.stem != 'smoke':
        assert cfg.mode == path.stem


def test_lr_end_redundant_penalty_and_bc_are_checked() -> None:
    with pytest.raises(ValueError, match='lr_end'):
        TrainConfig(lr_end=0.0)
    with pytest.raises(ValueError, match='redundant_penalty'):
        TrainConfig(redundant_penalty=-0.1)
    assert env_config(TrainConfig(redundant_penalty=0.3)).redundant_penalty == 0.3
    with pytest.raises(ValueError, match='bc_weight'):
        TrainConfig(bc_weight=-1.0)
    with pytest.raises(ValueError, match='bc_fade'):
        TrainConfig(bc_fade=0.0)
    with pytest.raises(ValueError, match='bc_teacher'):
        TrainConfig(bc_teacher='oracle')
    assert TrainConfig(bc_teacher='state').bc_teacher == 'state'


def test_actor_average_is_checked() -> None:
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match='actor_average'):
            TrainConfig(actor_average=bad)
    assert TrainConfig(actor_average=0.998).actor_average == 0.998


def test_vlc_fade_schedule() -> None:
    with pytest.raises(ValueError, match='vlc_fade'):
        TrainConfig(vlc_fade=-1)
    assert parse_config(['--vlc-fade', '5000']).vlc_fade == 5000
    const = TrainConfig(vlc_reward=0.1)
    assert [env_config(const, ep).vlc_reward for ep in (0, 9000)] == [0.1, 0.1]
    faded = TrainConfig(vlc_reward=0.1, vlc_fade=4000)
    got = [env_config(faded, ep).vlc_reward for ep in (0, 1000, 4000, 9000)]
    assert got == pytest.approx([0.1, 0.075, 0.0, 0.0])
