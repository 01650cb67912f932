"""Every command of the README and of its docs pages works as typed, in a fresh shell, from a
fresh clone.

Each ``sh`` block of README.md and of the docs pages it sends a newcomer to (``PAGES``) runs as
one ``bash -e`` script in a fresh clone of the repository (those pages of the working tree
copied in, the installed virtual environment linked as ``.venv``), in an empty environment: no
``PATH`` entry for the virtual environment, nothing activated.  A block that two pages share
runs once.  Long flights are shortened with ``--duration`` (the one change made to a command;
``sil bench run`` also measures its scaling table for 3 UAVs only, ``--scaling 3``);
a benchmark may exit 1 (a missed target is its verdict, printed), anything else must exit 0.
Every log a block names must then read back as a completed flight, and every figure directory
or file it names must exist.  ``python`` blocks run with the environment's interpreter.  A block
preceded by ``<!-- readme-test: skip ... -->`` is the set-up itself (installing, starting this
suite) and is not run.  ``text`` blocks (an autopilot's build, program output) are not run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The pages whose blocks run, README first; docs/remote-controllers.md is not one of them (its
#: blocks name other machines: ``HOST``, ``R``; tests/sil/processes/test_remote.py runs them).
PAGES = [README] + [ROOT / "docs" / f"{name}.md" for name in (
    "running", "logs", "mavlink", "security", "scenarios", "foxglove", "library", "fmi")]
SHORT_S = "2"
_BLOCK = re.compile(
    r"(<!-- readme-test: skip[^>]*-->\s*\n)?[ \t]*```(sh|python)\n(.*?)```", re.S)
_SIL = re.compile(
    r"(?P<cmd>\S*\.venv/bin/sil (?P<sub>run|world|fly|bench run|tuning-map)\b[^&#;|\n]*)")
_LINK = re.compile(r"\]\((?!https?://|#)([^)#\s]+)(?:#[^)]*)?\)")


@dataclass(frozen=True)
class Block:
    page: str
    heading: str
    language: str
    text: str
    skip: bool


def page_blocks(page: Path) -> list[Block]:
    """The ``sh`` and ``python`` blocks of ``page``, each with the heading it stands under."""
    text = page.read_text()
    blocks = []
    for match in _BLOCK.finditer(text):
        headings = re.findall(r"^## (.+)$", text[: match.start()], re.M)
        blocks.append(Block(page.stem, headings[-1] if headings else "top", match.group(2),
                            textwrap.dedent(match.group(3)), match.group(1) is not None))
    return blocks


def readme_blocks() -> list[Block]:
    """The blocks of README.md."""
    return page_blocks(README)


def blocks_to_run() -> list[Block]:
    """Every page's blocks that run, each text once (the first page that holds it)."""
    seen: set[str] = set()
    out = []
    for page in PAGES:
        for block in page_blocks(page):
            if not block.skip and block.text not in seen:
                seen.add(block.text)
                out.append(block)
    return out


def shortened(line: str) -> str:
    """``line`` with its long-running ``sil`` command given ``--duration``, and a benchmark's
    exit status 1 (a missed target) accepted."""
    def shorten(match: re.Match[str]) -> str:
        command = match.group("cmd").rstrip()
        if "--duration" in command or "--mavlink" in command or "--vehicle-links" in command:
            return match.group(0)
        extra = f" --duration {SHORT_S}"
        if match.group("sub") == "bench run" and "--scaling" not in command:
            extra += " --scaling 3"  # the larger formations fly the same code, for minutes
        return command + extra + match.group(0)[len(command):]

    line = _SIL.sub(shorten, line)
    if ".venv/bin/sil bench" in line:
        code, _, comment = line.partition(" #")
        line = f"{code.rstrip()} || [ $? -eq 1 ]" + (f"  #{comment}" if comment else "")
    return line


def named_outputs(block: Block) -> tuple[list[str], list[str]]:
    """The logs (``--log``) and the other outputs (``--out``, ``--plot``) a block names."""
    logs = re.findall(r"--log (\S+)", block.text)
    other = re.findall(r"--(?:out|plot) (\S+)", block.text)
    return logs, other


BLOCKS = blocks_to_run()


def _ids() -> list[str]:
    seen: dict[tuple[str, str], int] = {}
    out = []
    for block in BLOCKS:
        n = seen[block.page, block.heading] = seen.get((block.page, block.heading), 0) + 1
        out.append(f"{block.page}-{block.heading}-{n}".replace(" ", "_"))
    return out


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    where = tmp_path_factory.mktemp("readme") / "formation-sil"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(where)], check=True, timeout=120)
    for page in PAGES:  # the pages being written, not the last commit's
        shutil.copyfile(page, where / page.relative_to(ROOT))
    (where / ".venv").symlink_to(Path(sys.prefix))
    return where


def _fresh_environment(home: Path) -> dict[str, str]:
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8",
           "TERM": "dumb"}
    cache = os.environ.get("FORMATION_SIL_CACHE") or str(Path.home() / ".cache" / "formation-sil")
    env["FORMATION_SIL_CACHE"] = cache  # the FMU built once for the suite, not once per block
    return env


def test_the_readme_has_commands_to_run() -> None:
    assert any(b.language == "sh" and "sil run --uavs 3 --case 2" in b.text for b in BLOCKS)
    assert any(b.skip and "pytest" in b.text for b in readme_blocks())


def test_the_readme_sets_up_in_two_commands_and_has_a_quick_loop() -> None:
    setup = next(b for b in readme_blocks() if b.skip)
    commands = [line for line in setup.text.splitlines() if line.strip()]
    assert len(commands) == 2, commands
    assert "pip install -e '.[test]'" in commands[0]
    assert commands[1].startswith(".venv/bin/python -m pytest ")
    assert any(b.skip and '-m pytest -m "not slow"' in b.text for b in readme_blocks())


def test_the_pages_link_to_files_that_exist() -> None:
    broken = [f"{page.relative_to(ROOT)}: {target}" for page in PAGES
              for target in _LINK.findall(page.read_text())
              if not (page.parent / target).exists()]
    assert broken == []


def test_long_flights_are_shortened_and_benchmarks_may_miss() -> None:
    assert shortened(".venv/bin/sil run --uavs 3 --case 2   # x") == \
        f".venv/bin/sil run --uavs 3 --case 2 --duration {SHORT_S}   # x"
    assert shortened(".venv/bin/sil world --run-id r &") == \
        f".venv/bin/sil world --run-id r --duration {SHORT_S} &"
    assert shortened(".venv/bin/sil world --mavlink --uavs 3 &") == \
        ".venv/bin/sil world --mavlink --uavs 3 &"
    assert shortened(".venv/bin/sil bench fmu   # cost") == \
        ".venv/bin/sil bench fmu || [ $? -eq 1 ]  # cost"
    assert shortened(".venv/bin/sil bench run   # wall time") == \
        f".venv/bin/sil bench run --duration {SHORT_S} --scaling 3 || [ $? -eq 1 ]  # wall time"


@pytest.mark.parametrize("block", BLOCKS, ids=_ids())
def test_readme_block_runs_as_typed(block: Block, clone: Path, tmp_path: Path) -> None:
    env = _fresh_environment(tmp_path)
    if block.language == "python":
        done = subprocess.run([str(clone / ".venv" / "bin" / "python"), "-c", block.text],
                              cwd=clone, env=env, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
        return
    script = "\n".join(shortened(line) for line in block.text.replace("\\\n", "").splitlines())
    # Whatever the block leaves in the background is stopped when it ends.
    script = "trap 'status=$?; jobs -p | xargs -r kill 2>/dev/null; exit $status' EXIT\n" + script
    done = subprocess.run(["bash", "--noprofile", "--norc", "-e", "-c", script], cwd=clone,
                          env=env, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, f"{script}\n--- stdout\n{done.stdout}\n--- stderr\n{done.stderr}"
    base = clone / "docs" / "zenoh-auth" if block.text.startswith("cd docs/zenoh-auth") else clone
    logs, others = named_outputs(block)
    for log in logs:
        path = (base / log).resolve()
        assert path.is_file(), f"{log} was not written"
        info = subprocess.run([str(clone / ".venv" / "bin" / "sil"), "info", "--json", str(path)],
                              cwd=clone, env=env, capture_output=True, text=True, timeout=120)
        assert info.returncode == 0, info.stderr
        assert json.loads(info.stdout)["completed"], f"{log}: the flight did not complete"
    for other in others:
        assert (base / other).exists(), f"{other} was not written"
