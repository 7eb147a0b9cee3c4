# SPDX-License-Identifier: Apache-2.0
"""Edit a saved ``.npz`` model in place, for the tests that check each field is refused by name."""

import json
from pathlib import Path

import numpy as np


def rewrite(path: Path, change) -> Path:
    """Load the arrays of ``path``, let ``change`` edit the dict, write them back."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    change(arrays)
    np.savez(path, **arrays)
    return path


def header_change(**fields):
    """Return a ``change`` for :func:`rewrite` that updates fields of the JSON header."""
    def change(arrays):
        header = json.loads(str(arrays["header"]))
        header.update(fields)
        arrays["header"] = np.array(json.dumps(header))
    return change
