#!/usr/bin/env python3
"""
Benchmark start-up with a cold and a warm cache of the compiled kernels.

Three measurements, each timed on this process's monotonic clock from just before the
child process is started:

1. the live node ``rps-force-monitor`` (installed ``paper_3rps.yaml``, a namespace of
   its own): seconds to its ``monitoring ...`` log line on stderr and to the first
   ``actuator_forces`` a probe receives. The probe, a child process started and ready
   before the node, publishes ``platform_wrench`` (frame ``platform``, force z -50 N)
   and ``joint_states`` (the three actuated joints at ``--position`` m) with the
   sensor-data QoS at ``--rate`` Hz, and subscribes to ``actuator_forces`` (reliable);
   With ``--colcon``, the same node from a colcon install of this source tree, started
   with the cache the first warmed: the first start after ``colcon build``, warm because
   the kernels' cache is keyed by the sources, not by where they lie;
2. ``rps-force-solve`` for one pose (``--lengths``, the probe's pose and wrench), from
   start to exit;
3. ``python -c "import rps_force_monitor"``, from start to exit, for reference.

COLD: ``RPS_FORCE_MONITOR_CACHE`` is a fresh empty temporary folder, so the kernels
compile; WARM: the same folder again. The import's warm run uses the folder the node
warmed (every kernel cached). Each run also notes how many compiled-kernel files
(``*.nbc``) it added to the cache: a warm run that adds some did compile (the core's
sources changed between the runs, say), and its figure is flagged.

Every child runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and
``ROS_DOMAIN_ID=--domain-id`` (63 unless told). Prints medians over ``--repeat``
runs (each with a cold cache of its own), or one JSON object with ``--json``.
Run with the project's environment: ``.venv/bin/python bench/bench_startup.py``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import queue
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, IO

ACTUATORS = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
CACHE_ENVIRONMENT = 'RPS_FORCE_MONITOR_CACHE'


def _env(args: argparse.Namespace, cache: Path) -> dict[str, str]:
    """docs/interfaces.md section 1: DDS on this host only; the kernels cached in ``cache``."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(args.domain_id)
    env[CACHE_ENVIRONMENT] = str(cache)
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'  # the log line arrives when it is written
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def probe(args: argparse.Namespace) -> None:
    """Publish the inputs from the start; print when the first actuator_forces arrives."""
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    first: dict[str, Any] = {}

    def on_forces(msg: JointState) -> None:
        if not first:
            first.update(t=time.monotonic(), effort=list(msg.effort), name=list(msg.name))

    rclpy.init()
    node = rclpy.create_node('bench_startup_probe', namespace=args.namespace)
    joints = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    wrenches = node.create_publisher(WrenchStamped, 'platform_wrench', qos_profile_sensor_data)
    node.create_subscription(JointState, 'actuator_forces', on_forces,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    executor = EventsExecutor()
    executor.add_node(node)
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True
    signal.signal(signal.SIGUSR1, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print('ready', flush=True)
    period = 1.0 / args.rate
    start = time.monotonic()
    sent = 0
    subscribed: float | None = None
    while not stop and not first:
        now = time.monotonic()
        if now >= start + sent * period:
            stamp = time.time_ns()
            w = WrenchStamped()
            w.header.stamp.sec, w.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            w.header.frame_id = 'platform'
            w.wrench.force.z = args.force_z
            wrenches.publish(w)
            j = JointState()
            j.header.stamp = w.header.stamp
            j.name = ACTUATORS
            j.position = [args.position] * 3
            joints.publish(j)
            sent += 1
            if subscribed is None and joints.get_subscription_count() > 0:
                subscribed = time.monotonic()
        executor.spin_once(timeout_sec=max(0.0, start + sent * period - time.monotonic()))
    print(json.dumps({'first': first.get('t'), 'effort': first.get('effort'),
                      'name': first.get('name'), 'sent': sent, 'subscribed': subscribed}),
          flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def _lines(stream: IO[str], into: queue.Queue[tuple[float, str | None]]) -> None:
    """Put every line of ``stream`` in ``into`` with the time it arrived; None at the end."""
    for line in stream:
        into.put((time.monotonic(), line.rstrip('\n')))
    into.put((time.monotonic(), None))


def _reader(stream: IO[str] | None) -> queue.Queue[tuple[float, str | None]]:
    lines: queue.Queue[tuple[float, str | None]] = queue.Queue()
    assert stream is not None
    threading.Thread(target=_lines, args=(stream, lines), daemon=True).start()
    return lines


def _next_line(lines: queue.Queue[tuple[float, str | None]], timeout: float,
               watched: subprocess.Popen[str], what: str) -> tuple[float, str]:
    """Return the next line; raise RuntimeError when ``watched`` exits or time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            at, line = lines.get(timeout=0.2)
        except queue.Empty:
            if watched.poll() is not None:
                raise RuntimeError(f'{what} exited with status {watched.returncode}')
            continue
        if line is None:
            raise RuntimeError(f'{what}: its output ended')
        return at, line
    raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')


def _stop(process: subprocess.Popen[str], sig: int = signal.SIGINT) -> int | None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def _cache_files(cache: Path) -> set[Path]:
    return set(cache.rglob('*.nbc'))


def _cache_keys(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.iterdir() if p.is_dir()) if cache.is_dir() else []


def run_node(args: argparse.Namespace, cache: Path, namespace: str,
             install: Path | None = None) -> dict[str, Any]:
    """
    Start the node with a probe already publishing; time its log line and first output.

    ``install``: a colcon workspace's install folder, whose ``force_monitor`` is started
    (with that install's package first on the Python path) instead of this environment's.
    """
    from rps_force_monitor.params.share import share_directory

    env = _env(args, cache)
    command = [str(Path(sys.executable).parent / 'rps-force-monitor')]
    if install is not None:
        prefix = install / 'rps_force_monitor'
        site = next((prefix / 'lib').glob('python3*/site-packages'))
        env['PYTHONPATH'] = f'{site}:{env.get("PYTHONPATH", "")}'.rstrip(':')
        env['AMENT_PREFIX_PATH'] = str(prefix)
        command = [str(prefix / 'lib' / 'rps_force_monitor' / 'force_monitor')]
    before = _cache_files(cache)
    probe_process = subprocess.Popen(
        [sys.executable, __file__, '--role', 'probe', '--namespace', namespace,
         '--rate', str(args.rate), '--position', str(args.position),
         '--force-z', str(args.force_z)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe_out = _reader(probe_process.stdout)
    node: subprocess.Popen[str] | None = None
    try:
        _next_line(probe_out, 60, probe_process, 'the probe')  # 'ready': publishing
        config = share_directory() / 'config' / 'paper_3rps.yaml'
        start = time.monotonic()
        node = subprocess.Popen([*command, '--ros-args', '--params-file', str(config),
                                 '-r', f'__ns:={namespace}'],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
        node_err = _reader(node.stderr)
        deadline = start + args.timeout
        result: dict[str, Any] = {}
        while True:
            try:
                _, line = probe_out.get(timeout=0.2)
            except queue.Empty:
                if node.poll() is not None:
                    raise RuntimeError(f'the node exited with status {node.returncode}: '
                                       + ' | '.join(_drain(node_err)))
                if time.monotonic() > deadline:
                    raise RuntimeError(f'no actuator_forces within {args.timeout:g} s')
                continue
            if line is None:
                raise RuntimeError('the probe ended: ' + (probe_process.stderr.read()
                                                          if probe_process.stderr else ''))
            result = json.loads(line)
            break
        node_cpu = _cpu_seconds(node.pid)
        time.sleep(0.3)  # stderr lines in flight
        status = _stop(node)
        logged: float | None = None
        others: list[str] = []
        for at, text in _drain(node_err, with_times=True):
            if logged is None and 'monitoring ' in text and 'R = ' in text:
                logged = at - start
            elif text.strip():
                others.append(text.strip())
    finally:
        if node is not None:
            _stop(node)
        _stop(probe_process, signal.SIGUSR1)
    added = _cache_files(cache) - before
    return {'log_line_s': logged, 'first_output_s': result['first'] - start,
            'subscribed_s': (result['subscribed'] - start) if result['subscribed'] else None,
            'node_cpu_s_at_first_output': node_cpu, 'inputs_sent': result['sent'],
            'first_effort': result['effort'], 'exit_status': status,
            'kernels_compiled': len(added), 'stderr_other': others}


def _drain(lines: queue.Queue[tuple[float, str | None]],
           with_times: bool = False) -> list[Any]:
    out: list[Any] = []
    while True:
        try:
            at, line = lines.get_nowait()
        except queue.Empty:
            return out
        if line is not None:
            out.append((at, line) if with_times else line)


def run_command(args: argparse.Namespace, cache: Path, command: list[str]) -> dict[str, Any]:
    """Time ``command`` from start to exit; note its status, stderr and what it compiled."""
    before = _cache_files(cache)
    start = time.monotonic()
    # From /: python -c in a checkout would import its source tree, not the installed package.
    done = subprocess.run(command, env=_env(args, cache), stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True, timeout=args.timeout, cwd='/')
    wall = time.monotonic() - start
    return {'wall_s': wall, 'exit_status': done.returncode,
            'kernels_compiled': len(_cache_files(cache) - before),
            'stderr': [line for line in done.stderr.splitlines() if line.strip()]}


def one_repeat(args: argparse.Namespace, k: int, root: Path) -> dict[str, dict[str, Any]]:
    """One cold and one warm run of each measurement, each in a fresh cache folder."""
    python = sys.executable
    solve = [str(Path(python).parent / 'rps-force-solve'), '--lengths'] + [
        str(args.position)] * 3 + ['--platform-wrench', '0', '0', str(args.force_z), '0', '0',
                                   '0']
    imports = [python, '-c', 'import rps_force_monitor']
    caches = {name: root / f'{name}_{k}' for name in ('import', 'solve', 'node')}
    for folder in caches.values():
        folder.mkdir()
    runs: dict[str, dict[str, Any]] = {}
    runs['import cold'] = run_command(args, caches['import'], imports)
    runs['solve cold'] = run_command(args, caches['solve'], solve)
    runs['solve warm'] = run_command(args, caches['solve'], solve)
    namespace = f'/bench_startup_{os.getpid()}_{k}'
    runs['node cold'] = run_node(args, caches['node'], namespace + '_cold')
    runs['node warm'] = run_node(args, caches['node'], namespace + '_warm')
    if args.colcon is not None:  # another install of the same sources, the cache it finds
        runs['colcon warm'] = run_node(args, caches['node'], namespace + '_colcon',
                                       install=args.colcon)
    runs['import warm'] = run_command(args, caches['node'], imports)
    for name, folder in caches.items():
        keys = _cache_keys(folder)
        for run in runs:
            if run.startswith(name):
                runs[run]['cache_keys'] = keys
    return runs


def _colcon_install(workspace: Path) -> Path:
    """Build this source tree in a new colcon workspace; return its install folder."""
    source = Path(__file__).resolve().parents[1]
    shutil.copytree(source, workspace / 'src' / 'rps_force_monitor', ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info'))
    print('building a colcon workspace ...', file=sys.stderr, flush=True)
    subprocess.run([str(Path(sys.executable).parent / 'colcon'), 'build', '--event-handlers',
                    'console_direct-'], cwd=workspace, check=True, stdout=subprocess.DEVNULL)
    return workspace / 'install'


def _median(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return statistics.median(present) if present else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--repeat', type=int, default=3,
                        help='cold/warm pairs per measurement (default 3; a cold one takes '
                             'tens of seconds)')
    parser.add_argument('--rate', type=float, default=100.0, help='probe input rate (Hz)')
    parser.add_argument('--position', type=float, default=0.5,
                        help='the three actuated joint positions (m)')
    parser.add_argument('--force-z', type=float, default=-50.0,
                        help='platform_wrench force z, platform frame (N)')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='seconds to wait for one run before giving up')
    parser.add_argument('--domain-id', type=int, default=63, help='ROS_DOMAIN_ID of children')
    parser.add_argument('--keep-cache', action='store_true',
                        help='leave the temporary cache folders in place (their path is printed)')
    parser.add_argument('--colcon', nargs='?', type=Path, const=Path(), default=None,
                        metavar='WORKSPACE',
                        help='also start the node from a colcon install of this source tree '
                             '(built into a temporary workspace, or the install/ of '
                             'WORKSPACE if given) with the cache the node of this environment '
                             'warmed: the first start after colcon build')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--role', choices=('probe',), help=argparse.SUPPRESS)
    parser.add_argument('--namespace', default=f'/bench_startup_{os.getpid()}',
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'probe':
        return probe(args)

    root = Path(tempfile.mkdtemp(prefix='rps_bench_startup_'))
    if args.colcon == Path():
        args.colcon = _colcon_install(root / 'colcon_ws')
    elif args.colcon is not None:
        args.colcon = args.colcon / 'install'
    try:
        repeats = [one_repeat(args, k, root) for k in range(args.repeat)]
    finally:
        if not args.keep_cache:
            shutil.rmtree(root, ignore_errors=True)

    def med(run: str, key: str) -> float | None:
        return _median([r[run][key] for r in repeats])

    rows = [('node: start -> "monitoring" log line', med('node cold', 'log_line_s'),
             med('node warm', 'log_line_s')),
            *([('colcon install, first start -> log line', None,
                med('colcon warm', 'log_line_s')),
               ('colcon install, first start -> first output', None,
                med('colcon warm', 'first_output_s'))] if args.colcon is not None else []),
            ('node: start -> first actuator_forces', med('node cold', 'first_output_s'),
             med('node warm', 'first_output_s')),
            ('node: CPU s used by first output', med('node cold', 'node_cpu_s_at_first_output'),
             med('node warm', 'node_cpu_s_at_first_output')),
            ('rps-force-solve, one pose: start -> exit', med('solve cold', 'wall_s'),
             med('solve warm', 'wall_s')),
            ('python -c "import rps_force_monitor"', med('import cold', 'wall_s'),
             med('import warm', 'wall_s'))]
    notes: list[str] = []
    for k, r in enumerate(repeats):
        for run, values in r.items():
            tag = f'run {k + 1} {run}'
            if values.get('exit_status') not in (0, None):
                notes.append(f'{tag}: exit status {values["exit_status"]}')
            if run.endswith('warm') and run != 'import warm' and values['kernels_compiled']:
                # The colcon install's too: it shares the cache of the same sources.
                notes.append(f'{tag}: compiled {values["kernels_compiled"]} kernel files, '
                             'so it was not warm')
            if len(values.get('cache_keys', [])) > 1:
                notes.append(f'{tag}: cache holds several source keys {values["cache_keys"]} '
                             '(the core sources changed between runs)')
            for line in values.get('stderr', []) + values.get('stderr_other', []):
                notes.append(f'{tag} stderr: {line[:300]}')
    if args.json:
        print(json.dumps({'cores': os.cpu_count(), 'repeat': args.repeat,
                          'loadavg_after': os.getloadavg(),
                          'medians': [{'what': w, 'cold_s': c, 'warm_s': h} for w, c, h in rows],
                          'runs': repeats, 'notes': notes}, indent=2))
        return

    def cell(value: float | None) -> str:
        return f'{value:9.2f}' if value is not None else f'{"-":>9}'
    print(f'machine: {os.cpu_count()} cores, load average after the runs '
          + ' '.join(f'{x:.2f}' for x in os.getloadavg()))
    print(f'medians over {args.repeat} run(s), each with a fresh cache folder for its cold run')
    width = max(len(w) for w, _, _ in rows)
    print(f'{"what":<{width}}  {"cold (s)":>9}  {"warm (s)":>9}')
    for what, cold, warm in rows:
        print(f'{what:<{width}}  {cell(cold)}  {cell(warm)}')
    first = repeats[0]
    print(f'kernel files compiled: node cold {first["node cold"]["kernels_compiled"]}, '
          f'warm {first["node warm"]["kernels_compiled"]}; solve cold '
          f'{first["solve cold"]["kernels_compiled"]}, warm '
          f'{first["solve warm"]["kernels_compiled"]}; import '
          f'{first["import cold"]["kernels_compiled"]} (run 1)')
    print(f'first actuator_forces effort (N), run 1: cold {first["node cold"]["first_effort"]}, '
          f'warm {first["node warm"]["first_effort"]}')
    print(f'probe: joint_states and platform_wrench at {args.rate:g} Hz, positions '
          f'{args.position:g} m, force z {args.force_z:g} N (platform frame)')
    if args.keep_cache:
        print(f'cache folders kept under {root}')
    for note in notes:
        print('note: ' + note)


if __name__ == '__main__':
    main()
