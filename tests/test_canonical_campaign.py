"""The canonical campaign data/campaigns/rs10n-memoir regenerates byte-identically."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from kincal.cli import main
from kincal.model.kinematics import use_kernel

ROOT = Path(__file__).resolve().parents[1]
CANONICAL = ROOT / "data" / "campaigns" / "rs10n-memoir"


def documented_command() -> tuple[str, list[str]]:
    """The command of data/README.md: its kinematics kernel and the argument list of ``kincal``."""
    text = (ROOT / "data" / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).replace("\\\n", " ")
    words = shlex.split(block)
    start = words.index("kincal") + 1
    environment = dict(word.split("=", 1) for word in words[:start] if "=" in word)
    return environment.get("KINCAL_KINEMATICS", "numba"), words[start:]


def test_canonical_campaign_regenerates_byte_identically(tmp_path):
    # The data were written on the numpy reference kinematics, which the command names: the compiled
    # kernel agrees to rounding, not bit for bit (the last printed digit of a few positions).
    kernel, args = documented_command()
    assert kernel == "numpy"
    out = args.index("--out")
    assert args[out + 1] == "runs/rs10n-memoir"  # then copied into data/ (kincal never writes there)
    args[out + 1] = str(tmp_path / "regen")
    with use_kernel(kernel):
        assert main(args) == 0
    committed = sorted(p.name for p in CANONICAL.iterdir())
    assert committed == sorted(p.name for p in (tmp_path / "regen").iterdir() if p.name != ".kincal-output.json")
    for name in committed:
        assert (tmp_path / "regen" / name).read_bytes() == (CANONICAL / name).read_bytes(), name
