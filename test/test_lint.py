# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The standard ament_python lint tests, and the layering rule of the package's folders.

``ament_flake8`` (with its own configuration) and ``ament_pep257`` are ROS's linters; their
wheels install with the test requirements. ``ament_pep257`` runs with the Google convention,
because the docstrings are Google style (``Args:`` sections), which ament's own convention
would have underlined numpy-style; ament's exemptions for missing docstrings are kept.
``ament_copyright`` and ``ament_xmllint`` have no wheels in the package registry; their rules
are checked here directly: every source file carries the copyright and licence notice, and
``package.xml`` is well-formed and parses as a valid format-3 ROS package (catkin_pkg's parser,
which is what the ROS tools read it with).
"""

from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]
SOURCES = ['helipad_pose', 'test', 'bench', 'scripts', 'launch', 'setup.py']


def _python_files():
    for name in SOURCES:
        path = ROOT / name
        yield from ([path] if path.is_file() else sorted(path.rglob('*.py')))


@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=[str(ROOT / p) for p in SOURCES])
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors[:50])


@pytest.mark.linter
def test_pep257():
    from ament_pep257.main import main

    # The paths first: --add-ignore takes every word after it.
    argv = [str(ROOT / p) for p in SOURCES] + [
        '--convention', 'google', '--add-ignore', 'D100,D101,D102,D103,D104,D105,D106,D107']
    assert main(argv=argv) == 0, 'pep257 errors (see above)'


@pytest.mark.linter
def test_copyright_notice_in_every_source_file():
    def has_notice(path: Path) -> bool:
        head = path.read_text().split('\n', 3)[:3]
        return (any(line.startswith('# Copyright ') for line in head)
                and '# SPDX-License-Identifier: Apache-2.0' in head)
    missing = [str(p.relative_to(ROOT)) for p in _python_files() if not has_notice(p)]
    assert not missing, f'no copyright/licence header: {missing}'


@pytest.mark.linter
def test_package_xml_is_a_valid_format_3_manifest():
    from xml.etree import ElementTree

    from catkin_pkg.package import parse_package
    ElementTree.parse(ROOT / 'package.xml')   # well-formed
    warnings = []
    pkg = parse_package(str(ROOT / 'package.xml'), warnings=warnings)
    assert not warnings, warnings
    assert pkg.package_format == 3 and pkg.name == 'helipad_pose'
    assert pkg.get_build_type() == 'ament_python'
