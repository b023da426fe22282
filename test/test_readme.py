"""The README and doc/ say what the code does: tables current, commands real, links whole."""

import glob
import os
import re

from ground_height_corrector.docs import block, GENERATED
from ground_height_corrector.ros.parameters import markdown_table

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), '..'))
README_MAX_LINES = 400


def _read(name):
    with open(os.path.join(ROOT, name), encoding='utf-8') as stream:
        return stream.read()


def _markdown_files():
    files = ['README.md'] + sorted(
        os.path.relpath(path, ROOT)
        for path in glob.glob(os.path.join(ROOT, 'doc', '**', '*.md'), recursive=True))
    return [name.replace(os.sep, '/') for name in files]


def _prose(text):
    """Text outside fenced code blocks and inline code spans."""
    text = re.sub(r'^```.*?^```[^\n]*$', '', text, flags=re.S | re.M)
    return re.sub(r'`[^`\n]*`', '', text)


_LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')


def _links(text):
    return _LINK.findall(_prose(text))


def _slug(heading):
    """Return GitHub's anchor of a heading: lower case, punctuation dropped, spaces hyphens."""
    heading = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', heading.strip().lower())
    return re.sub(r'[^\w\- ]', '', heading).replace(' ', '-')


def _anchors(text):
    text = re.sub(r'^```.*?^```[^\n]*$', '', text, flags=re.S | re.M)
    seen, anchors = {}, set()
    for heading in re.findall(r'^#{1,6} (.+)$', text, re.M):
        slug = _slug(heading)
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f'{slug}-{count}')
    anchors.update(re.findall(r'<a (?:name|id)="([^"]+)"', text))
    return anchors


def test_readme_is_short():
    lines = _read('README.md').count('\n')
    assert lines <= README_MAX_LINES, (
        f'README.md has {lines} lines (at most {README_MAX_LINES}): move details into doc/')


def test_every_relative_link_points_to_an_existing_file_and_anchor():
    broken = []
    for name in _markdown_files():
        text = _read(name)
        for target in _links(text):
            if re.match(r'[a-z][a-z0-9+.-]*:', target):  # http:, https:, mailto:
                continue
            path, _, anchor = target.partition('#')
            if path:
                resolved = os.path.normpath(os.path.join(ROOT, os.path.dirname(name), path))
                if not resolved.startswith(ROOT + os.sep) or not os.path.exists(resolved):
                    broken.append(f'{name}: {target} (no such file)')
                    continue
            else:
                resolved = os.path.join(ROOT, name)
            if anchor and resolved.endswith('.md'):
                with open(resolved, encoding='utf-8') as stream:
                    if anchor not in _anchors(stream.read()):
                        broken.append(f'{name}: {target} (no such heading)')
    assert not broken, '\n'.join(broken)


def test_link_check_sees_links():
    # The check above must not pass because it found nothing to check.
    assert len(_links(_read('README.md'))) >= 10
    assert _slug('JSON summary (`--json FILE`, also `demo --json`)') == (
        'json-summary---json-file-also-demo---json')
    assert _slug("Predicting from the robot's state") == 'predicting-from-the-robots-state'


def test_parameter_table_is_generated_from_the_schema():
    assert block(_read('doc/parameters.md'), 'params-table') == (
        markdown_table().rstrip('\n')), (
        'doc/parameters.md is stale: run python -m ground_height_corrector.docs')


def test_json_key_table_is_generated_from_the_statistics():
    from ground_height_corrector.sim.stats import json_keys_table
    assert block(_read('doc/json.md'), 'json-keys') == json_keys_table().rstrip('\n'), (
        'doc/json.md is stale: run python -m ground_height_corrector.docs')


def test_every_generated_block_is_current():
    for name, marker, generate in GENERATED:
        assert block(_read(name), marker) == generate().rstrip('\n'), (
            f'{name} is stale: run python -m ground_height_corrector.docs')


def test_readme_links_the_generated_tables_and_the_index():
    readme = _read('README.md')
    for target in ('doc/parameters.md', 'doc/README.md'):
        assert f']({target}' in readme, target


def test_quickstart_is_two_make_targets_and_ci_runs_the_test_one():
    readme = _read('README.md')
    quick = readme.split('## Quickstart', 1)[1].split('```sh', 1)[1].split('```', 1)[0]
    commands = [line.split('#')[0].strip() for line in quick.strip().splitlines()]
    assert commands == ['make demo', 'make test']
    makefile = _read('Makefile')
    for target in ('demo', 'test'):
        assert re.search(rf'^{target}:', makefile, re.M), target
    assert re.search(r'^\s*(exec\s+)?make test\b', _read('.ci/run'), re.M)


def test_no_placeholders_left():
    for name in _markdown_files():
        text = _read(name)
        for marker in ('DEMO_TABLE', 'PARAMS_TABLE', 'DIAG_KEYS', 'FIGURES', 'BENCHMARKS',
                       'RELIABILITY', 'VALIDATION', 'TODO', 'TBD'):
            assert marker not in text, f'{name}: {marker}'
