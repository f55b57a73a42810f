"""Publish a trained policy into ``policies/``, its test-seed evaluation in the metadata.

Example::

    .venv/bin/python -m evlc_ros.learn.publish out/train/event-vlc policies/event-vlc

loads ``RUN/policy.json`` (validated), evaluates it with the harness on the test seeds
(``EVAL_SEED`` ..., 10,000 episodes by default, the same episodes as ``scripts/bench_swing.py``)
and writes ``DEST.safetensors`` + ``DEST.json`` with the result and a fresh checksum.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from evlc_ros.learn.policy_file import SwingPolicy, load_policy, save_policy
from evlc_ros.swing.env import SwingConfig
from evlc_ros.swing.harness import EVAL_SEED, EvalResult, evaluate


def evaluate_run(
    policy: SwingPolicy, episodes: int = 10_000, progress: bool = False, seed: int = EVAL_SEED
) -> tuple[EvalResult, SwingConfig]:
    """A trained policy on the test seeds, in an env with its run's own ``vlc_reward``."""
    cfg = policy.metadata['training'].get('config', {})
    env_cfg = SwingConfig(mode=policy.mode, vlc_reward=float(cfg.get('vlc_reward', 0.1)))
    return evaluate(policy, env_cfg, episodes, seed, progress=progress), env_cfg


def publish(
    run: str | Path, dest: str | Path, episodes: int = 10_000, progress: bool = False
) -> Path:
    """Evaluate ``run``'s policy on the test seeds and write it to ``dest``; returns the JSON."""
    src = Path(run)
    policy = load_policy(src / 'policy.json' if src.is_dir() else src)
    training = dict(policy.metadata['training'])
    res, env_cfg = evaluate_run(policy, episodes, progress)
    evaluation = {
        **res.summary(),
        'seed': EVAL_SEED,
        'harness': 'evlc_ros.swing.harness.evaluate',
        'vlc_reward': env_cfg.vlc_reward,
    }
    return save_policy(
        dest, policy.layers, mode=policy.mode, training=training, evaluation=evaluation
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: RUN DEST [--episodes N]."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('run', help='training output folder (or its policy.json)')
    ap.add_argument('dest', help='destination stem, e.g. policies/event-vlc')
    ap.add_argument('--episodes', type=int, default=10_000)
    args = ap.parse_args(argv)
    meta = publish(args.run, args.dest, args.episodes, progress=True)
    pol = load_policy(meta)
    ev = pol.metadata['evaluation']
    print(
        f'{meta}: {pol.mode.value} rate {100 * ev["rate_mean"]:.2f} ± {100 * ev["rate_se"]:.2f} % '
        f'steps {ev["steps_mean"]:.2f} ± {ev["steps_se"]:.2f} ({args.episodes} episodes)'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
