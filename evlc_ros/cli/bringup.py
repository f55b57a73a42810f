"""evlc-bringup: start the graph of N robots (and the simulated world) in separate processes.

::

    evlc-bringup --robots 3 --backend sim --mode event-vlc
    evlc-bringup --robots 1 --backend hardware --robot-ids 2      # on rover 2
    evlc-bringup --robots 3 --backend replay --bag out/demo/bag

Every robot's nodes run in namespace ``/robot<n>`` with the parameters of
``config/bringup/<backend>.yaml`` and ``config/robots/robot<n>.yaml`` (resolved into
``<log-dir>/params/robot<n>.yaml``). With ``--isolation node`` each node is a process of
its own (what ``ros2 launch`` does); with ``--isolation robot`` each robot's nodes share one
process (evlc_ros.nodes.container), which starts several times faster on a small machine.
The simulated world (``sim``), the replay node (``replay``) or a step clock (``hardware``)
runs beside them. Ctrl-C stops every process (SIGINT, then SIGTERM, then SIGKILL), none is
left behind; a process that dies is named with the tail of its log and the rest are stopped.
Without ``ros2`` on the machine this is the way to start the graph; on a robot with apt ROS
``launch/robots.launch.py`` does the same.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from evlc_ros.link.linecode import DEFAULT_BASE_PERIOD_US
from evlc_ros.loop.step import namespace
from evlc_ros.swing.harness import EVAL_SEED
from evlc_ros.swing.layout import N_ROBOTS, Mode

ROOT = Path(__file__).resolve().parents[2]
#: The nodes of one robot per backend, in start order.
ROBOT_NODES = {
    'sim': ('turntable', 'led_communication_node', 'usb_cam', 'landmark', 'event_publisher',
            'decoder', 'integration_msg_node', 'policypi'),
    'hardware': ('turntable', 'led_communication_node', 'usb_cam', 'landmark',
                 'event_publisher', 'decoder', 'integration_msg_node', 'policypi'),
    'replay': ('landmark', 'decoder', 'integration_msg_node', 'policypi'),
}  # fmt: skip
BACKENDS = tuple(ROBOT_NODES)


def config_dir() -> Path:
    """The package's config folder (the checkout's, or share/evlc_ros/config when installed)."""
    here = ROOT / 'config'
    if (here / 'bringup').is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory('evlc_ros')) / 'config'
    except (ImportError, LookupError):
        return here


@dataclass
class ProcSpec:
    """One process of the graph.

    Attributes:
        name: e.g. ``world`` or ``robot2/decoder`` (``robot2`` with robot isolation).
        argv: the command.
        log: its output file.
        main: the process whose end ends the run (the world, the replay).
        done_file: the main process writes this file when its work is done (``ok`` or the
            failure); the others are then stopped before it.
    """

    name: str
    argv: list[str]
    log: Path
    main: bool = False
    env: dict[str, str] = field(default_factory=dict)
    done_file: Path | None = None


def _resolve(value: Any, subs: dict[str, Any]) -> Any:
    if isinstance(value, dict):
        return {k: _resolve(v, subs) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, subs) for v in value]
    if isinstance(value, str) and '{' in value:
        text = value.format(**subs)
        typed = yaml.safe_load(text)  # '3' -> 3, 'true' -> True, a path stays a string
        return typed if isinstance(typed, int | float | bool) else text
    return value


def robot_params(
    backend: str, robot: int, subs: dict[str, Any], cfg_dir: Path | None = None
) -> dict[str, Any]:
    """The params-file content of robot ``robot``: keys ``/robot<n>/<node>``."""
    cfg_dir = cfg_dir or config_dir()
    base = yaml.safe_load((cfg_dir / 'bringup' / f'{backend}.yaml').read_text()) or {}
    own_path = cfg_dir / 'robots' / f'robot{robot}.yaml'
    own = (yaml.safe_load(own_path.read_text()) or {}) if own_path.exists() else {}
    subs = {**subs, 'robot': robot}
    ns = namespace(robot)
    out: dict[str, Any] = {}
    for key, section in [*base.items(), *own.items()]:
        name = key if key.startswith('/') else f'{ns}/{key}'
        params = _resolve((section or {}).get('ros__parameters', {}) or {}, subs)
        out.setdefault(name, {'ros__parameters': {}})['ros__parameters'].update(params)
    return out


def _node_argv(module: str, extra: Sequence[str], ros_args: Sequence[str]) -> list[str]:
    return [sys.executable, '-m', module, *extra, '--ros-args', *ros_args]


def plan(opts: argparse.Namespace) -> list[ProcSpec]:
    """The processes of the graph for the parsed command line."""
    log_dir = Path(opts.log_dir)
    (log_dir / 'params').mkdir(parents=True, exist_ok=True)
    lockstep = opts.backend == 'sim' and not opts.realtime
    subs = {
        'mode': opts.mode, 'seed': opts.seed, 'base_period_us': opts.base_period_us,
        'device_dir': str(opts.device_dir), 'use_sim_time': 'true' if lockstep else 'false',
    }  # fmt: skip
    specs: list[ProcSpec] = []
    if opts.backend == 'sim':
        world = [
            f'mode:={opts.mode}', f'seed:={opts.seed}', f'episodes:={opts.episodes}',
            f'steps:={opts.steps}', f'lockstep:={str(lockstep).lower()}',
            f'base_period_us:={opts.base_period_us}', f'device_dir:={opts.device_dir}',
            f'n_robots:={opts.robots}',
            f'latency_s:={opts.latency_s}', 'exit_when_done:=false',
            f'done_file:={(log_dir / "world.done").resolve()}',
        ]  # fmt: skip
        if opts.record:  # rcl refuses an empty value (`-p name:=`)
            world.append(f'record_path:={opts.record}')
        ros = [a for p in world + list(opts.world_param or []) for a in ('-p', p)]
        specs.append(ProcSpec('world', _node_argv('evlc_ros.nodes.world', (), ros),
                              log_dir / 'world.log', main=True,
                              done_file=(log_dir / 'world.done').resolve()))  # fmt: skip
        (log_dir / 'world.done').unlink(missing_ok=True)
    elif opts.backend == 'replay':
        if not opts.bag:
            raise SystemExit('evlc-bringup: --backend replay needs --bag')
        ros = ['-p', f'bag:={opts.bag}', '-p', 'wait_for_subscribers:=1', '-p',
               'start_delay_s:=1.0']  # fmt: skip
        specs.append(ProcSpec('replay', _node_argv('evlc_ros.nodes.replay', (), ros),
                              log_dir / 'replay.log', main=True))  # fmt: skip
    elif not opts.no_step_clock:
        ros = ['-p', f'mode:={opts.mode}', '-p', f'base_period_us:={opts.base_period_us}']
        specs.append(ProcSpec('step_clock', _node_argv('evlc_ros.nodes.step_clock', (), ros),
                              log_dir / 'step_clock.log'))  # fmt: skip
    ids = opts.robot_ids or list(range(1, opts.robots + 1))
    nodes = ROBOT_NODES[opts.backend]
    for n in ids:
        params = robot_params(opts.backend, n, subs)
        if opts.policy:
            params.setdefault(f'{namespace(n)}/policypi', {'ros__parameters': {}})[
                'ros__parameters'
            ]['policy_path'] = str(Path(opts.policy).resolve())
        for item in opts.robot_param or []:
            node, sep, rest = item.partition(':')
            name, sep2, value = rest.partition(':=')
            if not (sep and sep2 and node in nodes):
                raise SystemExit(f'evlc-bringup: --robot-param {item!r}: want NODE:NAME:=VALUE '
                                 f'with NODE one of {", ".join(nodes)}')  # fmt: skip
            params.setdefault(f'{namespace(n)}/{node}', {'ros__parameters': {}})[
                'ros__parameters'
            ][name] = yaml.safe_load(value)
        pfile = log_dir / 'params' / f'robot{n}.yaml'
        pfile.write_text(yaml.safe_dump(params, sort_keys=False))
        ros = ['-r', f'__ns:={namespace(n)}', '--params-file', str(pfile)]
        if opts.isolation == 'robot':
            extra = ['--nodes', ','.join(nodes)]
            if opts.backend == 'sim':  # every QoS of the world's graph is ours: no warnings due
                extra += ['--qos-events', 'off']
            argv = _node_argv('evlc_ros.nodes.container', extra, ros)
            specs.append(ProcSpec(f'robot{n}', argv, log_dir / f'robot{n}.log'))
            continue
        for node in nodes:
            argv = _node_argv(f'evlc_ros.nodes.{node}', (), ros)
            specs.append(ProcSpec(f'robot{n}/{node}', argv, log_dir / f'robot{n}_{node}.log'))
    return specs


def ros_env(backend: str, domain_id: int | None) -> dict[str, str]:
    """The environment of the graph: DDS kept on this host for sim and replay."""
    env = dict(os.environ)
    if backend != 'hardware':
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    elif 'ROS_DOMAIN_ID' not in env and backend != 'hardware':
        env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the child gets SIGTERM if the supervisor dies (even by SIGKILL): no orphans."""
    try:
        import ctypes

        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def stop_on_sigterm() -> None:
    """Turn SIGTERM (kill, a CI timeout) into KeyboardInterrupt, so the clean stop runs."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


class Supervisor:
    """Runs the processes, watches them, stops them all (no orphans).

    Args:
        specs: the processes, in start order.
        env: their environment.
        echo: copy the main process's output to this process's stdout.
    """

    def __init__(self, specs: list[ProcSpec], env: dict[str, str], echo: bool = True) -> None:
        self.specs = specs
        self.env = env
        self.echo = echo
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, Any] = {}
        self.failure = ''

    def start(self) -> None:
        """Start every process (each in its own session, so Ctrl-C reaches only us)."""
        for spec in self.specs:
            spec.log.parent.mkdir(parents=True, exist_ok=True)
            fh = spec.log.open('wb')
            self._logs[spec.name] = fh
            self.procs[spec.name] = subprocess.Popen(
                spec.argv, stdout=fh, stderr=subprocess.STDOUT, env={**self.env, **spec.env},
                cwd=ROOT, start_new_session=True, preexec_fn=_die_with_parent,
            )  # fmt: skip

    def alive(self) -> list[str]:
        """Names of the processes still running."""
        return [n for n, p in self.procs.items() if p.poll() is None]

    def watch(self, timeout_s: float | None = None, poll_s: float = 0.2) -> int:
        """Until the main process ends (0 when it succeeded), one dies, or the timeout."""
        main = next((s.name for s in self.specs if s.main), None)
        echo_pos = 0
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            if self.echo and main is not None:
                echo_pos = self._echo(main, echo_pos)
            for spec in self.specs:
                code = self.procs[spec.name].poll()
                if code is None and spec.done_file is not None and spec.done_file.exists():
                    if self.echo:
                        self._echo(spec.name, echo_pos)
                    result = spec.done_file.read_text().strip()
                    if result != 'ok':
                        self.failure = f'{spec.name}: {result}'
                        print(f'evlc-bringup: {self.failure}', file=sys.stderr, flush=True)
                        return 1
                    return 0
                if code is None:
                    continue
                if spec.main:
                    if self.echo:
                        self._echo(spec.name, echo_pos)
                    if code != 0:
                        self.failure = f'{spec.name} ended with exit code {code}'
                        self._tell_death(spec, code)
                    return code
                self.failure = f'{spec.name} died (exit code {code})'
                self._tell_death(spec, code)
                return 1
            if deadline is not None and time.monotonic() > deadline:
                return 0
            time.sleep(poll_s)

    def _echo(self, name: str, pos: int) -> int:
        spec = next(s for s in self.specs if s.name == name)
        self._logs[name].flush()
        try:
            with spec.log.open('rb') as fh:
                fh.seek(pos)
                data = fh.read()
        except OSError:
            return pos
        if data:
            sys.stdout.write(data.decode(errors='replace'))
            sys.stdout.flush()
        return pos + len(data)

    def _tell_death(self, spec: ProcSpec, code: int) -> None:
        tail = ''
        with contextlib.suppress(OSError):
            tail = '\n'.join(spec.log.read_text(errors='replace').splitlines()[-15:])
        print(f'evlc-bringup: {spec.name} exited with code {code}; its log is {spec.log}; '
              f'last lines:\n{tail}', file=sys.stderr, flush=True)  # fmt: skip

    def stop(self, grace_s: float = 10.0) -> None:
        """SIGINT every process (reverse start order), then SIGTERM, then SIGKILL."""
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 5.0),
                            (signal.SIGKILL, 5.0)):  # fmt: skip
            running = [(n, p) for n, p in reversed(self.procs.items()) if p.poll() is None]
            if not running:
                break
            for _, p in running:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, sig)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.poll() is None for _, p in running):
                time.sleep(0.05)
        for fh in self._logs.values():
            fh.close()


def add_graph_arguments(p: argparse.ArgumentParser) -> None:
    """The options evlc-bringup and evlc-demo share."""
    p.add_argument('--mode', default='event-vlc', choices=[str(m) for m in Mode])
    p.add_argument(
        '--seed',
        type=int,
        default=EVAL_SEED,
        help='episode e uses the env layout of seed + e (default %(default)s)',
    )
    p.add_argument('--episodes', type=int, default=20)
    p.add_argument('--steps', type=int, default=20, help='turns per episode')
    p.add_argument(
        '--base-period-us',
        type=int,
        default=DEFAULT_BASE_PERIOD_US,
        help='LED line-code base period (default %(default)s; the paper: 4000)',
    )
    p.add_argument(
        '--latency-s',
        type=float,
        default=0.005,
        help="the step timing's latency allowance for frame 2 in the exchange window",
    )
    p.add_argument(
        '--realtime', action='store_true', help='sim: real time instead of the lockstep sim clock'
    )
    p.add_argument(
        '--isolation',
        choices=('node', 'robot'),
        default='robot',
        help='one process per node, or per robot (default %(default)s)',
    )
    p.add_argument('--policy', help='start every policypi with this policy file')
    p.add_argument(
        '--world-param',
        action='append',
        metavar='NAME:=VALUE',
        help='extra world node parameter (sensor model etc.), repeatable',
    )
    p.add_argument(
        '--robot-param',
        action='append',
        metavar='NODE:NAME:=VALUE',
        help="a parameter of every robot's NODE, e.g. "
        'event_publisher:sim_background_rate_hz:=4.0 (the sensor model); repeatable',
    )
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: a random one)')


def check_graph_arguments(p: argparse.ArgumentParser, opts: argparse.Namespace) -> None:
    """Refuse, as argparse does (exit 2), what the graph's nodes would refuse once started.

    So that a bad value is one line before anything starts (or evlc-demo clears its output),
    not a node's traceback after it; a policy file is loaded and checked for the mode here too.
    """
    from evlc_ros.learn.policy_file import PolicyError, load_policy

    if opts.episodes < 1 or opts.steps < 1:
        p.error(f'--episodes and --steps must be >= 1, got {opts.episodes} and {opts.steps}')
    if opts.base_period_us <= 0:
        p.error(f'--base-period-us must be > 0, got {opts.base_period_us}')
    if not 0 <= opts.latency_s <= 10:
        p.error(f'--latency-s must be in 0 .. 10, got {opts.latency_s}')
    for item in opts.world_param or []:
        name, sep, _ = item.partition(':=')
        if not (sep and name and name.replace('_', '').replace('.', '').isalnum()):
            p.error(f'--world-param {item!r}: want NAME:=VALUE')
    for item in opts.robot_param or []:
        node, sep, rest = item.partition(':')
        name, sep2, _ = rest.partition(':=')
        if not (sep and sep2 and node and name):
            p.error(f'--robot-param {item!r}: want NODE:NAME:=VALUE')
    for flag in ('policy', 'swap_policy'):
        path = getattr(opts, flag, None)
        if path:
            try:
                load_policy(path, expected_mode=opts.mode)
            except PolicyError as exc:
                p.error(f'--{flag.replace("_", "-")}: {exc}')


def parser() -> argparse.ArgumentParser:
    """The evlc-bringup command line."""
    p = argparse.ArgumentParser(prog='evlc-bringup', description=__doc__.splitlines()[0])
    p.add_argument('--robots', type=int, default=N_ROBOTS, help='robots (default %(default)s)')
    p.add_argument(
        '--robot-ids', type=int, nargs='+', help='start only these robots (hardware: this rover)'
    )
    p.add_argument('--backend', choices=BACKENDS, default='sim')
    p.add_argument('--bag', help='replay: the recording to play')
    p.add_argument(
        '--no-step-clock',
        action='store_true',
        help='hardware: another machine runs the step clock',
    )
    p.add_argument('--log-dir', default='out/bringup', help='process logs and params')
    p.add_argument(
        '--device-dir',
        default=None,
        help='sim: where the world puts the device ptys (default <log-dir>/dev)',
    )
    p.add_argument('--record', help='sim: the world writes its step records here (JSON lines)')
    p.add_argument('--timeout-s', type=float, help='stop after this long')
    add_graph_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the graph until the world (or the replay) ends, Ctrl-C, or a node dies."""
    p = parser()
    opts = p.parse_args(argv)
    check_graph_arguments(p, opts)
    # the nodes run in the repository root: every path they are given is absolute
    opts.log_dir = str(Path(opts.log_dir).resolve())
    if opts.record:
        opts.record = str(Path(opts.record).resolve())
    if opts.robots != N_ROBOTS and opts.backend == 'sim':
        print(f'evlc-bringup: the simulated world and the policies are for {N_ROBOTS} robots; '
              f'--robots {opts.robots} is refused', file=sys.stderr)  # fmt: skip
        return 2
    opts.device_dir = opts.device_dir or str(Path(opts.log_dir).resolve() / 'dev')
    specs = plan(opts)
    sup = Supervisor(specs, ros_env(opts.backend, opts.domain_id))
    stop_on_sigterm()
    print(f'evlc-bringup: {len(specs)} processes for {opts.robots} robots ({opts.backend}, '
          f'{opts.mode}); logs in {opts.log_dir}', flush=True)  # fmt: skip
    code = 1
    try:
        sup.start()
        code = sup.watch(opts.timeout_s)
    except KeyboardInterrupt:
        print('evlc-bringup: stopping', flush=True)
        code = 0
    finally:
        sup.stop()
    left = sup.alive()
    if left:
        print(f'evlc-bringup: processes left running: {left}', file=sys.stderr)
        return 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
