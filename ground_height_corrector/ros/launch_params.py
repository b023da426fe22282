"""A parameters file the node reads under any namespace: its section keyed ``/**``.

rcl matches a params file's node key against the node's fully qualified name: the
packaged file's ``ground_height_corrector:`` section applies to
``/ground_height_corrector`` only, so a node launched into a namespace
(``/robot/ground_height_corrector``) would silently run without it. The launch file
passes :func:`any_namespace` of the chosen file instead: a copy with this node's
section (``ground_height_corrector``, ``/ground_height_corrector`` or ``/**``) under
``/**``, every other node's section as it was. No ROS imports, testable without launch.
"""

from __future__ import annotations

import os
import tempfile

import yaml

NODE_NAME = 'ground_height_corrector'
NODE_KEYS = ('/**', '/' + NODE_NAME, NODE_NAME)    # from the least to the most specific


def rekeyed(document: dict) -> dict:
    """Return ``document`` with this node's ``ros__parameters`` section under ``/**``.

    Sections of other nodes stay. Without a section of this node the document is
    returned unchanged (rcl and the node report what is missing).
    """
    if not isinstance(document, dict):
        return document
    ours = {}
    for key in NODE_KEYS:        # the more specific section wins a clash
        section = document.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            for group, values in section['ros__parameters'].items():
                if isinstance(values, dict) and isinstance(ours.get(group), dict):
                    ours[group] = {**ours[group], **values}
                else:
                    ours[group] = values
    if not ours:
        return document
    out = {key: value for key, value in document.items() if key not in NODE_KEYS}
    out['/**'] = {'ros__parameters': ours}
    return out


def any_namespace(path: str, directory: str | None = None) -> str:
    """Write the rekeyed copy of the params file ``path``; return the copy's path.

    A file that cannot be read or parsed is returned as it is, so that the node's own
    start-up check reports it with its usual one-line error.
    """
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
    except (OSError, yaml.YAMLError):
        return path
    fd, copy = tempfile.mkstemp(prefix=NODE_NAME + '_', suffix='.yaml', dir=directory)
    with os.fdopen(fd, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(rekeyed(document), stream, sort_keys=False, allow_unicode=True)
    return copy
