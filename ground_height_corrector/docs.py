"""Keep the generated doc tables in sync: ``python -m ground_height_corrector.docs``.

The parameter table lives in ``doc/parameters.md`` (from the parameter schema), the JSON
keys of ``evaluate --json`` in ``doc/json.md`` (from the statistics module); each between
``<!-- name:begin -->`` and ``<!-- name:end -->`` markers.
"""

from __future__ import annotations

import os
import re
import sys

from ground_height_corrector.ros.parameters import markdown_table
from ground_height_corrector.sim.stats import json_keys_table

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

# (file relative to the repository, block name, generator of the block's content)
GENERATED = (
    ('doc/parameters.md', 'params-table', markdown_table),
    ('doc/json.md', 'json-keys', json_keys_table),
)


def block(text: str, name: str) -> str:
    """Return the content between ``<!-- name:begin -->`` and ``<!-- name:end -->``."""
    match = re.search(rf'<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->', text, re.S)
    if match is None:
        raise KeyError(f'no {name} block')
    return match.group(1)


def replace_block(text: str, name: str, content: str) -> str:
    """Return ``text`` with the named block replaced by ``content``."""
    block(text, name)
    return re.sub(rf'(<!-- {name}:begin -->\n).*?(\n<!-- {name}:end -->)',
                  lambda m: m.group(1) + content + m.group(2), text, flags=re.S)


def main(argv=None) -> int:
    """Rewrite the generated tables: parameters (schema) and JSON keys (statistics)."""
    for relative, name, generate in GENERATED:
        path = os.path.join(ROOT, relative)
        with open(path, encoding='utf-8') as stream:
            text = stream.read()
        updated = replace_block(text, name, generate().rstrip('\n'))
        if updated != text:
            with open(path, 'w', encoding='utf-8') as stream:
                stream.write(updated)
            print(f'updated {relative}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
