"""Every command in the README and the docs runs as written.

The commands are the lines of the pages' fenced ``sh`` blocks (a trailing backslash joins
the next line) and the pages' fenced ``python`` blocks. The convention the pages follow:

* a line (or a python block's first line) whose comment starts with ``long`` (it takes
  minutes) or ``manual`` (it needs a display, a second terminal, another machine or a
  person) is not run. Each ``telehaptic`` command in it is parsed by the command's own
  parser instead, and each ``python scripts/NAME.py`` has its arguments parsed by the
  script's parser, so a renamed option or subcommand still fails;
* every other line runs as written in bash, with ``telehaptic`` and ``python`` those of
  this interpreter's environment, in a scratch folder per page with the repository's
  ``assets/`` and ``scripts/`` beside it; a page's lines run in order, so a later line may
  read what an earlier one wrote.

The other tests here hold the pages to their shape: the README's test command is the one
CI runs, the README stays short and maps every page of ``docs/``, and every relative link
and anchor resolves.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from telehaptic_mj.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
PAGES = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
"""The pages whose commands are run or parsed."""
LINKED = (*PAGES, ROOT / "CHANGELOG.md", *sorted((ROOT / "assets").rglob("*.md")))
"""The pages whose relative links must resolve."""
MARKERS = ("long", "manual")
"""A comment that starts with one of these marks a command the test parses but does not run."""
CONTROL = {"&&", "||", "|", ";", "&"}
REDIRECT = {">", ">>", "<", "2>", "&>"}
FOREIGN = {"python3", "pip", ".venv/bin/pip", ".venv/bin/ruff", ".venv/bin/pytest", "ray",
           "ssh", "printf", "jq"}
"""Programs the pages may name in a long or manual line that are not this project's (the
reader's setup, Ray's, the shell's): not checked."""
TELEHAPTIC = {"telehaptic", ".venv/bin/telehaptic"}
PYTHON = {"python", "python3", ".venv/bin/python"}
TIMEOUT_S = 120
"""A short command that runs longer than this is not short: the page should mark it."""
PARSE_ONLY = """\
import argparse, runpy, sys
parse = argparse.ArgumentParser.parse_args
def parse_only(self, args=None, namespace=None):
    parse(self, args, namespace)
    print("arguments parsed", file=sys.stderr)
    raise SystemExit(0)
argparse.ArgumentParser.parse_args = parse_only
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""
"""Runs a script (argv[1]) until its parser has parsed its arguments, then exits 0."""


@dataclass(frozen=True)
class Command:
    """One command of a page: its text, the line it starts on, its language (``sh`` or
    ``python``) and its marker (``long``, ``manual``) or None (run it)."""

    page: Path
    line: int
    lang: str
    text: str
    marker: str | None

    def where(self) -> str:
        """``page:line``, for messages."""
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def split_comment(line: str) -> tuple[str, str]:
    """(command, comment) of a shell line: the comment starts at the first ``#`` outside
    quotes that begins a word."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip(), line[i + 1:].strip()
    return line.rstrip(), ""


def marker_of(comment: str) -> str | None:
    """The marker a comment starts with (``long``, ``manual``), or None."""
    word = re.match(r"[a-z]+", comment)
    return word.group(0) if word and word.group(0) in MARKERS else None


def commands(page: Path) -> list[Command]:
    """The commands of ``page``'s fenced ``sh`` and ``python`` blocks, in page order."""
    out: list[Command] = []
    lines = page.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        fence = re.match(r"\s*```(\w*)\s*$", lines[i])
        if not fence:
            i += 1
            continue
        lang, start, body = fence.group(1), i + 2, []
        indent = len(lines[i]) - len(lines[i].lstrip())
        i += 1
        while i < len(lines) and not re.match(r"\s*```\s*$", lines[i]):
            body.append(lines[i][indent:].rstrip())
            i += 1
        i += 1
        if lang == "python":
            first = body[0].lstrip("# ") if body and body[0].startswith("#") else ""
            out.append(Command(page, start, lang, "\n".join(body), marker_of(first)))
        elif lang == "sh":
            joined, first = "", start
            for n, text in enumerate(body, start):
                text = text.strip()
                if not joined:
                    first = n
                if text.endswith("\\"):
                    joined += text[:-1] + " "
                    continue
                command, comment = split_comment(joined + text)
                joined = ""
                if command:
                    out.append(Command(page, first, lang, command, marker_of(comment)))
    return out


def parts(command: str) -> list[list[str]]:
    """The simple commands of a shell line (split at ``&&``, ``|``, ``;``, ``&``), each as
    its words without redirections, environment assignments or a ``time`` wrapper."""
    lexer = shlex.shlex(command, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    out: list[list[str]] = [[]]
    words = list(lexer)
    k = 0
    while k < len(words):
        word = words[k]
        if word in CONTROL:
            out.append([])
        elif word in REDIRECT:
            k += 1  # its file
        else:
            out[-1].append(word)
        k += 1
    cleaned = []
    for words in out:
        while words and re.match(r"[A-Za-z_]\w*=", words[0]):
            words = words[1:]
        if words and Path(words[0]).name == "time":
            words = words[1:]
            while words and words[0].startswith("-"):
                words = words[2:] if words[0] in ("-f", "-o") else words[1:]
        if words:
            cleaned.append(words)
    return cleaned


def parse_telehaptic(argv: list[str]) -> str | None:
    """None if ``telehaptic`` parses ``argv`` into a command to run, else why not."""
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
            args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return f"exit {exc.code}: {stderr.getvalue().strip()}"
    return None if getattr(args, "func", None) else "no command to run"


def parse_script(argv: list[str]) -> str | None:
    """None if ``python`` ``argv`` (a script and its arguments) parses, else why not."""
    script = ROOT / argv[0]
    if not script.is_file():
        return f"no script {argv[0]}"
    source = script.read_text(encoding="utf-8")
    if "parse_args" not in source and "main([" not in source:
        compile(source, str(script), "exec")
        return f"{argv[0]} parses no arguments" if argv[1:] else None
    # From the scripts' folder, so that the package imported is the installed one, not the
    # sources beside it (the script's own path is absolute).
    done = subprocess.run([sys.executable, "-c", PARSE_ONLY, str(script), *argv[1:]],
                          cwd=script.parent, capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    if done.returncode != 0 or "arguments parsed" not in done.stderr:
        return f"exit {done.returncode}: {done.stderr.strip()[-500:]}"
    return None


def parse_check(command: str) -> list[str]:
    """What is wrong with a long or manual shell line: each of its ``telehaptic`` and
    ``python scripts/...`` commands must parse; any other program must be a known one."""
    problems = []
    for words in parts(command):
        program, rest = words[0], words[1:]
        if program in TELEHAPTIC:
            problem = parse_telehaptic(rest)
        elif program in PYTHON and rest and rest[0].startswith("scripts/"):
            problem = parse_script(rest)
        elif program in FOREIGN:
            problem = None
        else:
            problem = f"unknown program {program!r}"
        if problem:
            problems.append(f"{' '.join(words)}: {problem}")
    return problems


def page_id(page: Path) -> str:
    """A page's path in the repository, as a test id."""
    return str(page.relative_to(ROOT))


@pytest.fixture(scope="module")
def bin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``python`` (this interpreter) and ``telehaptic`` (the entry point
    installed beside it), first on the commands' PATH."""
    entry = Path(sys.executable).parent / "telehaptic"
    assert entry.is_file(), f"no telehaptic entry point beside {sys.executable}"
    out = tmp_path_factory.mktemp("bin")
    # Wrappers, not symlinks: a venv's interpreter finds its environment from its own path.
    for name, target in (("python", sys.executable), ("telehaptic", entry)):
        (out / name).write_text(f'#!/bin/sh\nexec "{target}" "$@"\n', encoding="utf-8")
        (out / name).chmod(0o755)
    return out


@pytest.fixture(scope="module")
def built_loop(bin_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    """A first run, without a time limit: after an install it builds the loop (a minute or
    more), which no page's command should count against its own."""
    subprocess.run([str(bin_dir / "telehaptic"), "run", "--case", "3", "--duration", "0.01",
                    "--no-probe", "--quiet"], cwd=tmp_path_factory.mktemp("build"),
                   check=True, capture_output=True)


def test_the_pages_hold_commands_to_run_and_to_parse() -> None:
    found = [c for page in PAGES for c in commands(page)]
    assert sum(c.marker is None for c in found) >= 10
    assert sum(c.marker is not None for c in found) >= 30
    assert {c.lang for c in found} == {"sh", "python"}


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_the_short_commands_of_each_page_run_as_written(
    page: Path, bin_dir: Path, built_loop: None, tmp_path: Path
) -> None:
    (tmp_path / "assets").symlink_to(ROOT / "assets")
    (tmp_path / "scripts").symlink_to(ROOT / "scripts")
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    for command in commands(page):
        if command.marker is not None:
            continue
        argv = (["bash", "-o", "pipefail", "-c", command.text] if command.lang == "sh"
                else [sys.executable, "-c", command.text])
        done = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=TIMEOUT_S)
        assert done.returncode == 0, (
            f"{command.where()}: exit {done.returncode}: {command.text}\n{done.stderr[-2000:]}"
        )


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_the_long_and_manual_commands_of_each_page_parse(page: Path) -> None:
    problems = []
    for command in commands(page):
        if command.marker is None:
            continue
        if command.lang == "python":
            compile(command.text, command.where(), "exec")
        else:
            problems += [f"{command.where()}: {p}" for p in parse_check(command.text)]
    assert not problems, "\n".join(problems)


def test_a_renamed_option_or_subcommand_fails_the_parse_check() -> None:
    assert parse_check("telehaptic run --all --json out/cases.json") == []
    assert parse_check("telehaptic run --all --jsn out/cases.json")
    assert parse_check("telehaptic sweep --case 3 --params contact_k=1 --out x.csv")
    assert parse_check("telehaptic link swep --duration 12")
    assert parse_check("python scripts/long_runs.py --case 3 --duration 600") == []
    assert parse_check("python scripts/long_runs.py --cases 3")
    assert parse_check("python scripts/tune_pd.py --fast")
    assert parse_check("telehaptc run --all")


def test_a_marker_is_read_from_the_comment_only(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "```sh\ntelehaptic curve --expr '1 # long' --out a.json\n"
        "telehaptic run \\\n  --all  # long: minutes\n```\n", encoding="utf-8"
    )
    assert [(c.text, c.marker) for c in commands(page)] == [
        ("telehaptic curve --expr '1 # long' --out a.json", None),
        ("telehaptic run  --all", "long"),
    ]


def test_the_readme_test_command_is_the_one_ci_runs() -> None:
    # CI runs the README's test command as written (and may check more after it).
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    readme = [c.text for c in commands(ROOT / "README.md")]
    assert any(line.strip() in readme and "pytest" in line for line in ci), readme


def test_the_readme_is_at_most_200_lines_and_maps_every_docs_page() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"](docs/{page.name})" in text, f"the README's map leaves out docs/{page.name}"


def test_every_picture_in_docs_img_is_shown_on_a_page() -> None:
    text = "".join(page.read_text(encoding="utf-8") for page in PAGES)
    unshown = [p.name for p in sorted((ROOT / "docs" / "img").iterdir())
               if f"img/{p.name})" not in text]
    assert not unshown


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to ``-``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of ``page``'s headings."""
    text = page.read_text(encoding="utf-8")
    return {slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.MULTILINE)}


@pytest.mark.parametrize("page", LINKED, ids=page_id)
def test_every_relative_link_and_anchor_resolves(page: Path) -> None:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.DOTALL)
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(target)
        elif anchor and anchor not in anchors(file):
            broken.append(target)
    assert not broken, f"{page_id(page)}: {broken}"


@pytest.mark.parametrize("page", LINKED, ids=page_id)
def test_the_pages_cite_no_file_outside_the_repository(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert not re.findall(r"/work/|/home/|~/work", text)
