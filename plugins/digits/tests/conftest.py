"""Make ``domadapt_digits`` (and the core) importable when the distributions are not pip-installed.

Running ``pytest`` from the repository root collects these tests through the core's ``testpaths``; without this,
the plugin package would only be found with ``PYTHONPATH`` set by hand.
"""

import sys
from pathlib import Path

_PLUGIN = Path(__file__).resolve().parents[1]
for path in (_PLUGIN, _PLUGIN.parents[1]):  # plugins/digits, then the repository root (the core)
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
