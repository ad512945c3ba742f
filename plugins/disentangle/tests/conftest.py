"""Make ``domadapt_disentangle`` (and the core) importable when the distributions are not pip-installed."""

import sys
from pathlib import Path

_PLUGIN = Path(__file__).resolve().parents[1]
for path in (_PLUGIN, _PLUGIN.parents[1]):  # plugins/disentangle, then the repository root (the core)
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
