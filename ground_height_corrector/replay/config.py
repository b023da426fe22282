"""Which parameters a bag is replayed with: those the recording stored, or a file."""

from __future__ import annotations

import json

from ground_height_corrector.bags.reader import BagError, BagReader
from ground_height_corrector.bags.recorder import PARAMETERS_METADATA
from ground_height_corrector.model import params
from ground_height_corrector.ros import parameters as rosparams


def recorded_config(reader: BagReader) -> params.Config | None:
    """Return the corrector's parameters stored by ``demo --record`` (None if absent)."""
    record = reader.metadata.get(PARAMETERS_METADATA)
    if not record or 'parameters' not in record:
        return None
    try:
        flat = json.loads(record['parameters'])
        ours = {k: v for k, v in flat.items() if k.split('.', 1)[0] in params.SCHEMA}
        return params.from_dict(rosparams.nested(ours))
    except (ValueError, TypeError, AttributeError, params.ConfigError) as exc:
        raise BagError(f'the parameters stored in {reader.path} cannot be read: {exc}') from None


def config_differences(a: params.Config, b: params.Config) -> list[str]:
    """Parameter names whose values differ between two configs."""
    fa, fb = a.flat_items(), b.flat_items()
    return [name for name in fa if fa[name] != fb.get(name)]


def choose_config(reader: BagReader, path: str | None) -> tuple[params.Config, str]:
    """Return the config to replay with and a sentence saying where it came from."""
    recorded = recorded_config(reader)
    if path is None:
        if recorded is not None:
            return recorded, 'the corrector parameters stored in the bag'
        return params.load_config(None), ('the packaged default parameters (the bag stores '
                                          'none; pass the node\'s file with --config)')
    config = params.load_config(path)
    text = f'parameters from {path}'
    if recorded is not None:
        diff = config_differences(config, recorded)
        if diff:
            shown = ', '.join(diff[:5]) + (' ...' if len(diff) > 5 else '')
            text += (f' (differ from the recorded node in {len(diff)}: {shown}; its answers '
                     'are not expected to match)')
    return config, text
