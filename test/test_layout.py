# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The layering rule of the package's folders, core (no ROS) <- ros <- tools, and its sizes."""

from pathlib import Path
import subprocess
import sys


ROOT = Path(__file__).resolve().parents[1]


def _imports_after(statement: str, blocked: tuple[str, ...] = ()) -> set[str]:
    """Return the modules loaded by ``statement`` in a fresh interpreter.

    The modules ``blocked`` are made unimportable.
    """
    code = (
        'import sys\n'
        f'for name in {blocked!r}:\n'
        '    sys.modules[name] = None\n'
        f'{statement}\n'
        'print("\\n".join(sorted(k for k, v in sys.modules.items() if v is not None)))\n')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    return set(out.split())


def test_core_imports_without_ros():
    """Check that the algorithm floor imports no ROS at all.

    Every core module loads with rclpy and the message packages made unimportable.
    """
    modules = sorted(p.stem for p in (ROOT / 'helipad_pose' / 'core').glob('*.py')
                     if p.stem != '__init__')
    modules += sorted(p.name for p in (ROOT / 'helipad_pose' / 'core').iterdir()
                      if (p / '__init__.py').exists())
    statement = '\n'.join(f'import helipad_pose.core.{m}' for m in modules)
    statement += '\nfrom helipad_pose import Camera, Estimator, HMarker, estimate_pose'
    loaded = _imports_after(statement, ('rclpy', 'sensor_msgs', 'geometry_msgs',
                                        'diagnostic_msgs', 'rcl_interfaces', 'builtin_interfaces'))
    assert not {m for m in loaded if m.split('.')[0] in ('rclpy', 'sensor_msgs')}


def test_bridge_loads_neither_the_detector_nor_opencv():
    loaded = _imports_after('import helipad_pose.ros.bridge')
    assert 'cv2' not in loaded
    assert not {m for m in loaded if m.startswith(('helipad_pose.core.detect',
                                                   'helipad_pose.core.estimator',
                                                   'helipad_pose.core.camera'))}


def _package_imports(path: Path) -> set[str]:
    """Return the helipad_pose modules that ``path`` imports, as absolute dotted names."""
    import ast
    package = list(path.relative_to(ROOT).with_suffix('').parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[:len(package) - node.level + 1]
            found.add('.'.join(base + ([node.module] if node.module else [])))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                node.module or '']
            found.update(n for n in names if n.startswith('helipad_pose.'))
    return found


def test_floors_import_only_downward():
    """Check that each floor imports only from the floors below it.

    core imports nothing of ros/ or tools/; ros/ nothing of tools/; tools/ may use both.
    """
    allowed = {'core': {'core'}, 'ros': {'core', 'ros'},
               'tools': {'core', 'ros', 'tools'}}
    for floor, ok in allowed.items():
        for path in (ROOT / 'helipad_pose' / floor).rglob('*.py'):
            for module in _package_imports(path):
                rest = module.split('.', 1)[1] if '.' in module else ''
                assert any(rest == o or rest.startswith(o + '.') for o in ok), (
                    f'{path.relative_to(ROOT)} imports {module}')


#: Rooms of the house: no module over this many lines, no function over MAX_FUNCTION_LINES.
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 80
#: Functions over the limit while their owners rework them (path -> function names). Remove an
#: entry once it is split: test_size_exceptions_are_still_needed fails on one nothing needs.
SIZE_EXCEPTIONS: dict[str, set[str]] = {}


def _oversized(path: Path) -> tuple[int, dict[str, int]]:
    """Return a source file's line count and its functions over MAX_FUNCTION_LINES (lines)."""
    import ast
    text = path.read_text()
    long = {}
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1       # def line to the last, no decorators
            if length > MAX_FUNCTION_LINES:
                long[node.name] = max(length, long.get(node.name, 0))
    return len(text.splitlines()), long


def _sources() -> list[Path]:
    return sorted([*(ROOT / 'helipad_pose').rglob('*.py'), *(ROOT / 'bench').glob('*.py')])


def test_no_module_over_450_lines_and_no_function_over_80():
    """Keep every module of the package and the benchmarks under the size limits."""
    over = []
    for path in _sources():
        rel = str(path.relative_to(ROOT))
        allowed = SIZE_EXCEPTIONS.get(rel, set())
        lines, long = _oversized(path)
        if lines > MAX_MODULE_LINES:
            over.append(f'{rel}: {lines} lines')
        over += [f'{rel}: {name}() {n} lines' for name, n in long.items() if name not in allowed]
    assert not over, (f'over {MAX_MODULE_LINES} lines a module or {MAX_FUNCTION_LINES} a '
                      'function: ' + '; '.join(over))


def test_size_exceptions_are_still_needed():
    """Drop an exception once its module is split: the list only shrinks."""
    unneeded = []
    for rel, allowed in SIZE_EXCEPTIONS.items():
        path = ROOT / rel
        if not path.exists():
            unneeded.append(f'{rel} (gone)')
            continue
        unneeded += [f'{rel}: {name}()' for name in allowed if name not in _oversized(path)[1]]
    assert not unneeded, 'remove from SIZE_EXCEPTIONS: ' + ', '.join(unneeded)
