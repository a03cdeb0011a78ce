# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Reading a YAML file with a one-line error for everything that can be wrong with it.

Camera files and parameter files come from users: a missing file, binary junk, a YAML syntax
error each become one :class:`YamlFileError` line (PyYAML's own messages span several lines
and binary data raises ``UnicodeDecodeError``), never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import HelipadError


class YamlFileError(HelipadError):
    """A YAML file cannot be read or parsed (the message is one line naming the file)."""


def load_yaml_file(path: str | Path) -> Any:
    """Return the parsed content of a YAML file (None for an empty one).

    Raises:
        YamlFileError: unreadable file, not UTF-8 text, or invalid YAML.
    """
    import yaml

    try:
        text = Path(path).read_text(encoding='utf-8')
    except UnicodeDecodeError:
        raise YamlFileError(f'{path} is not a YAML text file (binary data)') from None
    except OSError as err:
        raise YamlFileError(f'cannot read {path}: {err.strerror or err}') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        problem = getattr(err, 'problem', None) or str(err).splitlines()[0]
        raise YamlFileError(f'{path} is not valid YAML{where}: {problem}') from None
