"""Message definitions as rosbag2 stores them: the installed ``.msg`` text with its dependencies.

rosbag2's MCAP storage writes one schema per message type, named ``pkg/msg/Type``, in
``ros2msg`` encoding. Its data is the type's ``.msg`` file from the package's installed
share directory, followed by every message type it uses (depth first, each package's
dependencies in sorted order, each type once), each after a separator line of 80 ``=``
and a ``MSG: pkg/Type`` line. The MCAP ROS 2 decoders parse exactly that text.

The share directory is found the way ``ament_index`` does (``AMENT_PREFIX_PATH``) and,
without a sourced workspace, next to the package's Python module: ``<prefix>/share/<pkg>``
for a module in ``<prefix>/lib/pythonX.Y/site-packages/<pkg>`` (the ROS wheels in a
virtual environment, or ``/opt/ros/<distro>``). Imports no rclpy.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import json
import os
import pathlib
import re
import sys

SEPARATOR = '=' * 80
# What rosbag2's definition cache takes as field types: the first word of a line.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
MAX_DEPTH = 50


class DefinitionError(LookupError):
    """A message type whose definition or Python class is not installed (message says why)."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, namespace, type)."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise DefinitionError(f'{type_name!r} is not a ROS message type name (pkg/msg/Type)')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def type_name_of(message_class) -> str:
    """Return ``pkg/msg/Type`` of a generated message class (or of an instance)."""
    cls = message_class if isinstance(message_class, type) else type(message_class)
    package = cls.__module__.split('.', 1)[0]
    return f'{package}/msg/{cls.__name__}'


def message_class(type_name: str):
    """Return the generated class of ``pkg/msg/Type`` (as rosidl_runtime_py's get_message)."""
    package, namespace, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f'{package}.{namespace}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise DefinitionError(f'message type {type_name} is not installed (no Python module '
                              f'{package}.{namespace} with a class {name})') from None


@functools.lru_cache(maxsize=None)
def share_directory(package: str) -> pathlib.Path:
    """Return the installed ``share/<package>`` directory; DefinitionError if there is none."""
    candidates = []
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        marker = pathlib.Path(prefix, 'share', 'ament_index', 'resource_index', 'packages',
                              package)
        if marker.exists():
            candidates.append(pathlib.Path(prefix, 'share', package))
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py -> <prefix>/share/<package>
        candidates.extend(parent / 'share' / package
                          for parent in pathlib.Path(spec.origin).resolve().parents)
    candidates.append(pathlib.Path(sys.prefix, 'share', package))
    for path in candidates:
        if path.is_dir():
            return path
    raise DefinitionError(f'no installed share directory for the ROS package {package!r} '
                          '(looked in AMENT_PREFIX_PATH and next to its Python module)')


def _definition_file(type_name: str, suffix: str) -> pathlib.Path:
    package, namespace, name = split_type_name(type_name)
    path = share_directory(package) / namespace / f'{name}{suffix}'
    if not path.is_file():
        raise DefinitionError(f'no {suffix} file for {type_name} in {path.parent}')
    return path


@functools.lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    return _definition_file(type_name, '.msg').read_text(encoding='utf-8')


def dependencies(text: str, package: str) -> list[str]:
    """List the message types a ``.msg`` text uses, sorted, as ``pkg/Type``."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in PRIMITIVE_TYPES:
            continue
        found.add(name if '/' in name else f'{package}/{name}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """Return the ``ros2msg`` schema text of ``type_name`` as rosbag2 writes it."""
    seen = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionError(f'message definition of {type_name} nests too deeply')
        text = _msg_text(name)
        package = split_type_name(name)[0]
        for dep in dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                text += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
        return text

    return append(type_name, MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """Return the ``RIHS01_...`` hash from the installed type description ('' if unknown)."""
    try:
        path = _definition_file(type_name, '.json')
        doc = json.loads(path.read_text(encoding='utf-8'))
    except (DefinitionError, OSError, ValueError):
        return ''
    canonical = '/'.join(split_type_name(type_name))
    for entry in doc.get('type_hashes', []):
        if entry.get('type_name') == canonical:
            return str(entry.get('hash_string', ''))
    return ''
