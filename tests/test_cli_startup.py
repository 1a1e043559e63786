"""What the command line loads before it works: the heavy libraries only where a command needs them.

Each case runs in a fresh interpreter (``sys.modules`` of this test process says nothing): ``kincal
--help`` loads no numpy, and ``kincal fk``, which reads a robot file without a rotation, loads no
scipy (``scipy.spatial`` alone costs about 0.25 s of every such command).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
from kincal.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})), file=sys.stderr)
"""


def _top_level_modules(*argv: str) -> set[str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, check=False)
    return set(json.loads(proc.stderr.strip().splitlines()[-1]))


@pytest.mark.parametrize("argv, absent", [
    (("--help",), {"numpy", "scipy", "numba", "matplotlib", "pandas"}),
    (("fk", "rs10n", "--joints", "0,-20,10,0,30,0"), {"scipy", "matplotlib", "pandas"}),
])
def test_a_command_loads_only_what_it_needs(argv, absent):
    loaded = _top_level_modules(*argv)
    assert "kincal" in loaded
    assert not absent & loaded, f"kincal {' '.join(argv)} loaded {sorted(absent & loaded)}"
