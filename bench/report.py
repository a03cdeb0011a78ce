# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""docs/BENCHMARKS.md, one section per benchmark script, each rewritten only by its own.

A section is the text between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``; a script
replaces its own and leaves the others as they are (a new one is appended).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import sys

import cv2
import numpy as np


ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS_MD = ROOT / 'docs' / 'BENCHMARKS.md'


def write_section(path: Path, name: str, text: str) -> None:
    """Replace section ``name`` of the markdown file ``path`` by ``text`` (or append it)."""
    start, end = f'<!-- bench:{name} -->', f'<!-- /bench:{name} -->'
    block = f'{start}\n{text.strip()}\n{end}'
    old = path.read_text() if path.exists() else ''
    if start in old and end in old:
        head, rest = old.split(start, 1)
        new = head + block + rest.split(end, 1)[1]
    else:
        new = (old.rstrip() + '\n\n' if old.strip() else '') + block + '\n'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(new)


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the benchmarks' common ``--out`` (the markdown) and ``--json`` (the rows)."""
    parser.add_argument('--out', type=Path, default=BENCHMARKS_MD, help='the markdown to update')
    parser.add_argument('--json', type=Path, help='write every scored row here')


def publish(args: argparse.Namespace, name: str, text: str, results: dict) -> None:
    """Write section ``name`` of ``args.out``, the rows to ``args.json`` if asked; print it."""
    write_section(args.out, name, text)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    print(text)


def this_run(argv: list[str] | None = None) -> str:
    """Return a run's options as the docs quote them: without the files it wrote."""
    argv = sys.argv[1:] if argv is None else argv
    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ('--out', '--json', '--images'):
            skip = True
        elif not a.startswith(('--out=', '--json=', '--images=')):
            kept.append(a)
    return ' '.join(kept) or 'default'


def machine_line() -> str:
    """Return the date and the machine a section was measured on."""
    return (f'Measured {datetime.date.today().isoformat()} on {platform.machine()} '
            f'({os.cpu_count()} cores, one thread, {platform.python_implementation()} '
            f'{platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}).')


def verdict(met: bool) -> str:
    """Return how a target reads in the tables."""
    return 'met' if met else '**not met**'
