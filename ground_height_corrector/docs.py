"""Keep generated README sections in sync: ``python -m ground_height_corrector.docs``."""

from __future__ import annotations

import os
import re
import sys

from ground_height_corrector.ros.parameters import markdown_table
from ground_height_corrector.sim.stats import json_keys_table

README = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'README.md')


def block(text: str, name: str) -> str:
    """Return the content between ``<!-- name:begin -->`` and ``<!-- name:end -->``."""
    match = re.search(rf'<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->', text, re.S)
    if match is None:
        raise KeyError(f'README has no {name} block')
    return match.group(1)


def replace_block(text: str, name: str, content: str) -> str:
    """Return ``text`` with the named block replaced by ``content``."""
    block(text, name)
    return re.sub(rf'(<!-- {name}:begin -->\n).*?(\n<!-- {name}:end -->)',
                  lambda m: m.group(1) + content + m.group(2), text, flags=re.S)


def main(argv=None) -> int:
    """Rewrite the README's generated tables: parameters (schema) and JSON keys (stats)."""
    path = os.path.normpath(README)
    with open(path, encoding='utf-8') as stream:
        text = stream.read()
    updated = replace_block(text, 'params-table', markdown_table().rstrip('\n'))
    updated = replace_block(updated, 'json-keys', json_keys_table().rstrip('\n'))
    if updated != text:
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(updated)
        print(f'updated {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
