"""evlc-bringup's supervisor: a dead node is named, Ctrl-C or kill stops all, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from evlc_ros.cli.bringup import ProcSpec, Supervisor, parser, plan, robot_params

SLEEPER = [sys.executable, '-c', 'import time\nwhile True: time.sleep(0.1)']


def _alive(pid: int) -> bool:
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def test_a_node_that_dies_is_named_and_the_rest_are_stopped(tmp_path: Path, capsys) -> None:
    specs = [
        ProcSpec('world', SLEEPER, tmp_path / 'world.log', main=True),
        ProcSpec(
            'robot1/decoder',
            [sys.executable, '-c', 'import sys; print("boom"); sys.exit(3)'],
            tmp_path / 'dec.log',
        ),
    ]
    sup = Supervisor(specs, dict(os.environ), echo=False)
    sup.start()
    assert sup.watch(timeout_s=30) == 1
    sup.stop(grace_s=2)
    err = capsys.readouterr().err
    assert 'robot1/decoder exited with code 3' in err
    assert 'boom' in err
    assert sup.alive() == []


def test_the_main_process_done_file_ends_the_run_and_stops_the_others_first(
    tmp_path: Path,
) -> None:
    done = tmp_path / 'world.done'
    specs = [ProcSpec('world', SLEEPER, tmp_path / 'w.log', main=True, done_file=done),
             ProcSpec('robot1', SLEEPER, tmp_path / 'r.log')]  # fmt: skip
    sup = Supervisor(specs, dict(os.environ), echo=False)
    sup.start()
    done.write_text('ok')
    assert sup.watch(timeout_s=30) == 0
    sup.stop(grace_s=2)
    assert sup.alive() == []


def test_killing_the_supervisor_leaves_no_orphan(tmp_path: Path) -> None:
    # A supervisor in its own process, SIGKILLed: its children must go with it.
    script = textwrap.dedent(f"""
        import os, sys, time
        from pathlib import Path
        from evlc_ros.cli.bringup import ProcSpec, Supervisor
        sleeper = {SLEEPER!r}
        sup = Supervisor([ProcSpec('a', sleeper, Path({str(tmp_path)!r}) / 'a.log'),
                          ProcSpec('b', sleeper, Path({str(tmp_path)!r}) / 'b.log')],
                         dict(os.environ), echo=False)
        sup.start()
        print(' '.join(str(p.pid) for p in sup.procs.values()), flush=True)
        time.sleep(600)
    """)
    proc = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(pids) == 2
    assert all(_alive(p) for p in pids)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids)


def test_the_plan_puts_every_robot_in_its_namespace_with_its_own_parameters(
    tmp_path: Path,
) -> None:
    opts = parser().parse_args(['--log-dir', str(tmp_path), '--isolation', 'node'])
    opts.device_dir = str(tmp_path / 'dev')
    specs = plan(opts)
    names = [s.name for s in specs]
    assert names[0] == 'world'
    assert specs[0].main
    assert len(names) == 1 + 3 * 8
    assert 'robot3/policypi' in names
    params = robot_params('sim', 2, {'mode': 'radio', 'seed': 5, 'base_period_us': 250,
                                     'device_dir': '/d', 'use_sim_time': 'true'})  # fmt: skip
    led = params['/robot2/led_communication_node']['ros__parameters']
    assert led['robot_id'] == 2
    assert led['mode'] == 'radio'
    assert led['base_period_us'] == 250
    assert led['port'] == '/d/robot2/m5stick'
    assert params['/**']['ros__parameters']['use_sim_time'] is True
