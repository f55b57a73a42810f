"""Where a Simple Swing policy loses landmarks: misses per step, and what the robots do then.

For each policy file, plays the harness's episodes and prints:

- landmark-steps out of sight per step t (0 = the start), per 1000 episodes;
- the *late* misses (steps >= ``--late``, when the oracle misses none): how many episodes have
  one, how many late steps such an episode misses (a histogram: the tail is the episodes stuck
  for good), and in how many of those steps 0, 1, 2 or 3 robots were turning (|turn| > 5 % of
  the 30-degree limit) and some landmark was seen by two robots while another was seen by none;
  and in how many such a shared landmark had a watcher that heard from no other of its watchers
  (it cannot know the landmark is shared: in event-VLC, the watchers that do not see each other);
- over all robot-steps, how often the keeper rule decides otherwise on the robot's observation
  than on what the whole team sees (``policies.keeper_holds`` against ``keeper_holds_team``):
  how often the robot cannot tell from what it received whether it keeps a landmark alone.

Examples::

    .venv/bin/python scripts/swing_misses.py policies/radio-id.json --episodes 1000
    .venv/bin/python scripts/swing_misses.py out/train/radio-id/policy.json --seed 3000000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

for var in ('NUMBA_NUM_THREADS', 'OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(var, '1')

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from evlc_ros.learn.policy_file import load_policy  # noqa: E402
from evlc_ros.swing.env import AGENTS, SimpleSwingEnv, SwingConfig, unpack_state  # noqa: E402
from evlc_ros.swing.harness import EVAL_SEED  # noqa: E402
from evlc_ros.swing.layout import N_LANDMARKS, N_ROBOTS  # noqa: E402
from evlc_ros.swing.policies import keeper_holds, keeper_holds_team  # noqa: E402

TURNING = 0.05  # |action| above this is a turn (1.5 degrees)


def analyse(path: str, episodes: int, seed: int, late: int, progress: bool) -> dict[str, Any]:
    """Play ``episodes`` episodes of the policy at ``path``; return the miss statistics."""
    pol = load_policy(path)
    env = SimpleSwingEnv(config=SwingConfig(mode=pol.mode))
    steps = env.config.max_steps
    per_step = np.zeros(steps + 1)
    late_steps: list[int] = []
    turning = np.zeros(N_ROBOTS + 1, np.int64)
    dup = hidden = differ = robot_steps = 0
    robots = np.arange(N_ROBOTS)
    it: Any = range(episodes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=Path(path).name, unit='ep')
    for k in it:
        obs, _ = env.reset(seed=seed + k)
        actions = []
        while env.agents:
            angles, seen_all = unpack_state(np.repeat(env.state()[None], N_ROBOTS, axis=0))
            own = keeper_holds(np.stack([obs[a] for a in AGENTS]))
            team = keeper_holds_team(seen_all[:, :, N_ROBOTS:], angles, robots)
            differ += int((own != team).sum())
            robot_steps += N_ROBOTS
            act = pol(obs)
            actions.append([float(np.asarray(act[a]).reshape(-1)[0]) for a in env.agents])
            obs, *_ = env.step(act)
        insight = np.array([r.landmarks_in_sight for r in env.records])
        per_step += N_LANDMARKS - insight.sum(axis=1)
        missing = [t for t in range(late, steps + 1) if not insight[t].all()]
        if not missing:
            continue
        late_steps.append(len(missing))
        for t in missing:
            # the turn chosen after seeing step t (none after the last step)
            a = np.abs(actions[t]) if t < steps else np.zeros(N_ROBOTS)
            turning[int((a > TURNING).sum())] += 1
            rec = env.records[t]
            seen = rec.seen[:, N_ROBOTS:]
            dup += bool((seen.sum(axis=0) >= 2).any())
            hidden += _hidden_share(seen, rec.senders)
    n_late = sum(late_steps)
    return {
        'policy': path,
        'mode': pol.mode.value,
        'episodes': episodes,
        'seed': seed,
        'misses_per_step_per_1000': [round(1000 * float(m) / episodes, 1) for m in per_step],
        'late_from_step': late,
        'episodes_with_late_miss': len(late_steps),
        'late_miss_steps': n_late,
        'late_steps_per_episode_hist': np.bincount(late_steps, minlength=steps - late + 2)[
            1:
        ].tolist(),
        'late_steps_by_robots_turning': turning.tolist(),
        'late_steps_with_a_landmark_seen_twice': dup,
        'late_steps_with_a_share_a_watcher_cannot_know': hidden,
        'keeper_rule_own_vs_team_differs': differ / robot_steps,
    }


def _hidden_share(seen: np.ndarray, senders: list[list[int]]) -> bool:
    """Whether a landmark seen by several robots has a watcher that heard none of the others."""
    for m in range(seen.shape[1]):
        watchers = [k for k in range(seen.shape[0]) if seen[k, m]]
        if len(watchers) >= 2 and any(
            not any(j in senders[i] for j in watchers if j != i) for i in watchers
        ):
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    """Command line: POLICY... [--episodes N] [--seed S] [--late T] [--json FILE]."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('policies', nargs='+', help='policy .json files')
    ap.add_argument('--episodes', type=int, default=1000)
    ap.add_argument('--seed', type=int, default=EVAL_SEED, help='first episode seed [test seeds]')
    ap.add_argument('--late', type=int, default=4, help='first step counted as late [4]')
    ap.add_argument('--json', default='', help='also write the numbers here')
    ap.add_argument('--no-progress', action='store_true')
    args = ap.parse_args(argv)
    out = []
    for path in args.policies:
        r = analyse(path, args.episodes, args.seed, args.late, not args.no_progress)
        out.append(r)
        print(f'{path} ({r["mode"]}, {r["episodes"]} episodes from seed {r["seed"]})')
        print('  misses per step per 1000 episodes:', r['misses_per_step_per_1000'])
        print(
            f'  late (step >= {r["late_from_step"]}): {r["episodes_with_late_miss"]} episodes, '
            f'{r["late_miss_steps"]} steps; steps per such episode (1..):',
            r['late_steps_per_episode_hist'],
        )
        print(
            '  late steps by robots turning (0, 1, 2, 3):',
            r['late_steps_by_robots_turning'],
            f'; with a landmark seen twice: {r["late_steps_with_a_landmark_seen_twice"]}',
            f'(a watcher cannot know it: {r["late_steps_with_a_share_a_watcher_cannot_know"]})',
        )
        print(
            '  robot-steps (all, before the last) whose keeper rule differs on the own '
            f'observation and on the team: {100 * r["keeper_rule_own_vs_team_differs"]:.1f} %'
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
