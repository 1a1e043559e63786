"""The canonical campaign data/campaigns/rs10n-memoir regenerates byte-identically."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from kincal.cli import main

ROOT = Path(__file__).resolve().parents[1]
CANONICAL = ROOT / "data" / "campaigns" / "rs10n-memoir"


def documented_command() -> list[str]:
    """The command of data/README.md, as the argument list of ``kincal``."""
    text = (ROOT / "data" / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).replace("\\\n", " ")
    words = shlex.split(block)
    start = words.index("kincal") + 1
    return words[start:]


def test_canonical_campaign_regenerates_byte_identically(tmp_path):
    args = documented_command()
    out = args.index("--out")
    assert args[out + 1] == "runs/rs10n-memoir"  # then copied into data/ (kincal never writes there)
    args[out + 1] = str(tmp_path / "regen")
    assert main(args) == 0
    committed = sorted(p.name for p in CANONICAL.iterdir())
    assert committed == sorted(p.name for p in (tmp_path / "regen").iterdir() if p.name != ".kincal-output.json")
    for name in committed:
        assert (tmp_path / "regen" / name).read_bytes() == (CANONICAL / name).read_bytes(), name
