"""Every command the README shows is copy-paste correct: its flags parse, its make target exists.

The fenced ``bash`` blocks of README.md are read line by line (a trailing backslash joins
the next line; comments and a trailing ``&`` are dropped).  A ``ddouble …`` line must parse
with the real command-line parser (nothing runs); a ``make …`` line must name a target of
the Makefile.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from ddouble.cli import build_parser

REPO = Path(__file__).resolve().parents[1]


def _command_lines() -> list[str]:
    text = (REPO / "README.md").read_text()
    lines: list[str] = []
    for block in re.findall(r"```(?:bash|sh|shell)\n(.*?)```", text, flags=re.S):
        joined = block.replace("\\\n", " ")
        for line in joined.splitlines():
            words = shlex.split(line, comments=True)
            if words and words[-1] == "&":
                words = words[:-1]
            if words and words[0] in ("ddouble", "make"):
                lines.append(shlex.join(words))
    return lines


COMMANDS = _command_lines()


def test_the_readme_shows_commands_of_both_kinds() -> None:
    assert sum(c.startswith("ddouble ") for c in COMMANDS) >= 20
    assert {"make demo", "make test"} <= set(COMMANDS)


@pytest.mark.parametrize("line", [c for c in COMMANDS if c.startswith("ddouble ")])
def test_every_readme_ddouble_command_parses(line: str, capsys) -> None:
    words = shlex.split(line)[1:]
    try:
        build_parser().parse_args(words)
    except SystemExit as exc:
        pytest.fail(f"{line!r} does not parse: {capsys.readouterr().err.strip()} ({exc})")


def test_every_readme_make_command_names_a_target() -> None:
    makefile = (REPO / "Makefile").read_text()
    targets = set(re.findall(r"^([A-Za-z][\w.-]*):", makefile, flags=re.M))
    for line in (c for c in COMMANDS if c.startswith("make ")):
        for target in shlex.split(line)[1:]:
            if "=" not in target and not target.startswith("-"):
                assert target in targets, f"{line!r}: no make target {target!r}"


@pytest.mark.slow
def test_the_readme_picture_is_the_one_its_command_makes(tmp_path):
    """Byte for byte on a CPU of the kind (and with the kernels) its sidecar records; on
    another kind, where the pins are expected but not yet seen to give the same bits, the
    same picture to within a few grey levels in a few pixels."""
    import numpy as np
    from PIL import Image

    from ddouble import numerics
    from ddouble.cli import main

    side = json.loads((REPO / "docs" / "images" / "demo_walk.json").read_text())
    readme = " ".join((REPO / "README.md").read_text().split())
    assert side["command"] in readme  # the command the README gives
    assert shlex.split(side["command"])[-2] == "--out"
    out = tmp_path / "picture"
    assert main([*shlex.split(side["command"])[1:-2], "--out", str(out)]) == 0
    made_file, shipped_file = out / side["file"], REPO / "docs" / "images" / "demo_walk.png"
    if (numerics.fingerprint(), numerics.cpu_level()) == (side["numerics"], side["cpu_level"]):
        assert made_file.read_bytes() == shipped_file.read_bytes()
    else:
        made = np.asarray(Image.open(made_file).convert("RGB"), dtype=np.int16)
        shipped = np.asarray(Image.open(shipped_file).convert("RGB"), dtype=np.int16)
        assert made.shape == shipped.shape
        diff = np.abs(made - shipped)
        assert diff.max() <= 8 and np.count_nonzero(diff) <= 1e-4 * diff.size
