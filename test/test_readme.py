"""
Every shell block of the README runs as printed, so that none can drift.

A shell block is a fenced ``bash``, ``sh`` or ``console`` block (a ``console`` block's
commands are its lines that start with ``$ ``), or a block of any language marked
``run``. A marker is an HTML comment on the line just before the block's fence:

- ``<!-- readme-test: skip: REASON -->``: not run here (it creates the environment the
  suite runs in, say); its test is skipped with REASON, which must be given;
- ``<!-- readme-test: until "TEXT" -->``: a command that runs until it is stopped: it
  must print TEXT, then it gets SIGINT (Ctrl-C) and must exit 0;
- ``<!-- readme-test: run -->``: run a block of another language as a shell block.

Each block runs on its own, with ``bash -euo pipefail``, in a fresh folder laid out as a
clone after ``./scripts/test``: ``.venv/bin`` holds the installed commands (a colcon
install space's under ``colcon test``) and ``config/`` the installed configuration. It
must exit 0. As in test/cli/test_warm.py, the commands run after the warm-up that
``./scripts/test`` does, so none may add a compiled kernel to the cache or say that it
compiles.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

from helpers import installed_command
import pytest
from rps_force_monitor.core.compiled import cache_directory
from rps_force_monitor.params.share import share_directory

README = Path(__file__).resolve().parents[1] / 'README.md'
SHELLS = ('bash', 'sh', 'console')
MARKER = re.compile(r'<!--\s*readme-test:\s*(.*?)\s*-->')
NOTICE = 'compiling the kernels into'  # what a command says before it compiles
TIMEOUT = 300.0


@dataclass(frozen=True)
class Block:
    """One fenced block of the README: where it starts, its language, marker and script."""

    line: int
    language: str
    marker: str
    script: str

    @property
    def runs(self) -> bool:
        """Return whether the block is a shell block the test runs or skips."""
        return self.language in SHELLS or self.marker == 'run'


def readme_blocks(text: str) -> list[Block]:
    """Return every fenced block of ``text`` with the marker on the line before it."""
    blocks, lines = [], text.splitlines()
    k = 0
    while k < len(lines):
        fence = re.match(r'^```\s*(\S*)\s*$', lines[k])
        if not fence:
            k += 1
            continue
        end = next((j for j in range(k + 1, len(lines)) if lines[j].strip() == '```'), None)
        assert end is not None, f'README.md:{k + 1}: a fence that is never closed'
        marker = MARKER.fullmatch(lines[k - 1].strip()) if k else None
        body = lines[k + 1:end]
        if fence.group(1) == 'console':
            body = [line[2:] for line in body if line.startswith('$ ')]
        blocks.append(Block(k + 1, fence.group(1), marker.group(1) if marker else '',
                            '\n'.join(body) + '\n'))
        k = end + 1
    return blocks


BLOCKS = [block for block in readme_blocks(README.read_text(encoding='utf-8')) if block.runs]


def _sandbox(root: Path, script: str) -> Path:
    """Lay out a clone after ``./scripts/test``: the installed commands and configuration."""
    bin_dir = root / '.venv' / 'bin'
    bin_dir.mkdir(parents=True)
    for name in sorted(set(re.findall(r'\b(rps-[a-z-]+[a-z])\b', script))):
        (bin_dir / name).symlink_to(installed_command(name))
    (bin_dir / 'python').write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
    (bin_dir / 'python').chmod(0o755)
    share = root / '.venv' / 'share'
    share.mkdir()
    (share / 'rps_force_monitor').symlink_to(share_directory())
    (root / 'config').symlink_to(share_directory() / 'config')
    return bin_dir


def _kernels() -> set[Path]:
    cache = cache_directory()
    return set(cache.rglob('*.nbi')) if cache is not None else set()


def _stop(process: subprocess.Popen[str]) -> None:
    """End whatever the block left running: its whole process group."""
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _run_until(process: subprocess.Popen[str], text: str) -> tuple[int, str]:
    """Wait until ``process`` prints ``text``, then send it SIGINT; return status and output."""
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(iter(process.stdout.readline, '')),
                              daemon=True)
    reader.start()
    deadline = time.monotonic() + TIMEOUT
    while text not in ''.join(output) and process.poll() is None:
        assert time.monotonic() < deadline, f'no {text!r} after {TIMEOUT} s:\n' + ''.join(output)
        time.sleep(0.1)
    assert process.poll() is None, 'ended before it was stopped:\n' + ''.join(output)
    os.killpg(process.pid, signal.SIGINT)
    status = process.wait(timeout=60)
    reader.join(timeout=10)
    return status, ''.join(output)


def test_the_readme_has_its_blocks_and_markers():
    """Every marker stands before a block, every skip says why; the uses have examples."""
    text = README.read_text(encoding='utf-8')
    blocks = readme_blocks(text)
    lines = text.splitlines()
    fenced = {block.line - 2 for block in blocks}
    for k, line in enumerate(lines):
        if MARKER.search(line):
            assert k in fenced, f'README.md:{k + 1}: a marker not on the line before a block'
    for block in BLOCKS:
        assert block.marker in ('', 'run') or re.fullmatch(r'skip: \S.*|until "[^"]+"',
                                                           block.marker), block
    run = ''.join(block.script for block in BLOCKS if not block.marker.startswith('skip'))
    for command in ('rps-force-monitor', 'rps-force-replay', 'rps-force-fleet', 'rps-force-map',
                    'rps-force-solve', 'rps-bag-play', 'rps-bag-record', 'rps-force-demo'):
        assert f'.venv/bin/{command}' in run, f'no example of {command} runs'
    skipped = ''.join(block.script for block in BLOCKS if block.marker.startswith('skip'))
    assert './scripts/demo' in skipped and './scripts/test' in skipped


@pytest.mark.parametrize('block', BLOCKS, ids=[f'line{block.line}' for block in BLOCKS])
def test_a_readme_block_runs_as_printed(block, tmp_path):
    """Run one block in a clone's layout: exit 0, and no kernel compiled after the warm-up."""
    if block.marker.startswith('skip'):
        pytest.skip(f'README.md:{block.line}: {block.marker[len("skip:"):].strip()}')
    root = tmp_path / 'clone'
    bin_dir = _sandbox(root, block.script)
    env = {**os.environ, 'PATH': f'{bin_dir}{os.pathsep}{os.environ.get("PATH", "")}'}
    before = _kernels()
    process = subprocess.Popen(['bash', '-euo', 'pipefail', '-c', block.script], cwd=root,
                               env=env, text=True, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, start_new_session=True)
    try:
        until = re.fullmatch(r'until "([^"]+)"', block.marker)
        if until:
            status, output = _run_until(process, until.group(1))
        else:
            try:
                output, _ = process.communicate(timeout=TIMEOUT)
            except subprocess.TimeoutExpired:
                _stop(process)
                output, _ = process.communicate()
                pytest.fail(f'README.md:{block.line}: still running after {TIMEOUT} s:\n{output}')
            status = process.returncode
    finally:
        _stop(process)
    assert status == 0, f'README.md:{block.line}: exit {status}\n{block.script}\n{output}'
    assert NOTICE not in output, output
    added = _kernels() - before
    assert not added, (block.line, sorted(path.name for path in added))
