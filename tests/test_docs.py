"""The Markdown pages against the code: commands parsed, Python blocks run (compiled elsewhere), links resolved.

The conventions (the markers of long blocks) are documented in docs/guide/README.md.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import importlib.util
import io
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from coolingtower.cli import build_parser
from helpers import load_script

ROOT = Path(__file__).resolve().parents[1]
DOC_PAGES = [*sorted(ROOT.glob("*.md")), *sorted((ROOT / "docs").rglob("*.md"))]
"""Every Markdown page of the repository (README.md, BENCHMARKS.md, docs/**): their commands are parsed
and their relative links must resolve."""
GUIDE_PAGES = [ROOT / "README.md", *sorted((ROOT / "docs" / "guide").glob("*.md"))]
"""The pages whose Python blocks run; those of the other pages are compiled and their imports resolved."""

FENCE = re.compile(r"^```(\w*)\s*$")
MARKER = re.compile(r"^<!--\s*docs-test:\s*(.*?)\s*-->\s*$")
RUN_WITH = re.compile(r"^run with (.+?) -> (.*)$")
INLINE_CODE = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)\)")
SHELL_OPERATORS = {"&&", "||", ";", "|", "&"}
SHELL_KEYWORDS = {"do", "then", "else", "time", "!"}
"""Words before a command that are not the command."""
SHELL_VARIABLE = re.compile(r"\$(?:\{(\w+)\}|(\w+))")
OWN_PACKAGES = ("coolingtower_env", "surrogates", "agents")
PLANT_PAGE = ROOT / "docs" / "guide" / "own_plant.md"
"""The page whose bash blocks run: in order, in one bash, on the synthetic plant's export."""
PLANT_DAYS = 20
"""Days of the synthetic plant the plant page runs on: enough for a last segment with whole days."""


cli_reference = load_script("cli_reference")
layout_reference = load_script("layout_reference")


@dataclass(frozen=True)
class Block:
    """A fenced block of a Markdown page: its language, text, first line (1-based) and docs-test marker."""

    page: Path
    language: str
    text: str
    line: int
    marker: str | None

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def split_page(page: Path) -> tuple[list[Block], list[tuple[int, str]]]:
    """The fenced blocks of ``page`` and its other lines (number, text)."""
    blocks: list[Block] = []
    prose: list[tuple[int, str]] = []
    lines = page.read_text(encoding="utf-8").split("\n")
    inside, language, start, body, marker, previous = False, "", 0, [], None, ""
    for number, line in enumerate(lines, 1):
        fence = FENCE.match(line.strip())
        if not inside and fence:
            found = MARKER.match(previous.strip())
            inside, language, start, body, marker = True, fence.group(1), number + 1, [], found and found.group(1)
        elif inside and line.strip() == "```":
            blocks.append(Block(page, language, "\n".join(body) + "\n", start, marker))
            inside = False
        elif inside:
            body.append(line)
        else:
            prose.append((number, line))
        previous = line
    if inside:
        raise ValueError(f"{page}: the block opened at line {start - 1} is never closed")
    return blocks, prose


# -- commands --------------------------------------------------------------------------------------
def _is_coolingtower(token: str) -> bool:
    return token.rsplit("/", 1)[-1] == "coolingtower"


def shell_commands(script: str) -> list[list[str]]:
    """The argument lists of every ``coolingtower`` call in a bash block (continuations, comments, quotes
    over several lines and ``&&``/``|``/``;`` chains handled; a ``for NAME in A B`` loop's ``$NAME`` is A)."""
    tokens, pending = [], ""
    for line in script.replace("\\\n", " ").split("\n"):  # a line ends a command, unless a quote spans it
        lexer = shlex.shlex(pending + line, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        lexer.commenters = "#"
        try:
            tokens += [*lexer, ";"]
            pending = ""
        except ValueError:  # "No closing quotation": the quoted text goes on on the next line
            pending += line + "\n"
    if pending:
        raise ValueError(f"a quotation is never closed: {pending!r}")
    calls, current, loop_values = [], [], {}
    for token in tokens:
        if token in SHELL_OPERATORS or token in {"(", ")"}:
            words = [word for word in current if not re.match(r"^\w+=", word)]  # VAR=value prefixes
            while words and words[0] in SHELL_KEYWORDS:
                words = words[1:]
            if len(words) > 3 and words[0] == "for" and words[2] == "in":  # for NAME in VALUES: NAME is the first
                loop_values[words[1]] = words[3]
            if words and _is_coolingtower(words[0]):
                calls.append([SHELL_VARIABLE.sub(lambda found: loop_values.get(found.group(1) or found.group(2),
                                                                               found.group(0)), word)
                              for word in words[1:]])
            current = []
        else:
            current.append(token)
    return calls


def bash_commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every ``coolingtower`` call in the bash blocks of the pages."""
    found = []
    for page in DOC_PAGES:
        for block in split_page(page)[0]:
            if block.language in {"bash", "sh", "shell", "console"}:
                found += [(block.where, argv) for argv in shell_commands(block.text)]
    return found


def inline_commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every inline code span that starts with ``coolingtower``; a synopsis as its
    first form (brackets dropped, ``a|b`` read as ``a``, a table's ``\\|`` as ``|``)."""
    found = []
    for page in DOC_PAGES:
        for number, line in split_page(page)[1]:
            for span in INLINE_CODE.findall(line):
                words = span.replace("\\|", "|").replace("[", " ").replace("]", " ").split()
                if words and _is_coolingtower(words[0]):
                    found.append((f"{page.relative_to(ROOT)}:{number}", [word.split("|")[0] for word in words[1:]]))
    return found


def strict_parser() -> argparse.ArgumentParser:
    """The CLI's parser, with abbreviations off: a flag renamed to a prefix of another must not pass."""
    parser = build_parser()
    for sub in (parser, *cli_reference.subcommand_parsers(parser).values()):
        sub.allow_abbrev = False
    return parser


def parse_error(argv: list[str]) -> str | None:
    """argparse's complaint about ``argv`` (None: it parses), without running the command."""
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
            strict_parser().parse_args(argv)
    except SystemExit as error:
        if error.code:
            return stderr.getvalue().strip().splitlines()[-1]
    return None


def mention_error(argv: list[str]) -> str | None:
    """For a command named in prose: its subcommand exists and every ``--flag`` is one of its options."""
    if not argv:
        return None
    known = cli_reference.subcommand_parsers(build_parser())
    if argv[0] not in known:
        return f"unknown subcommand {argv[0]!r}"
    options = known[argv[0]]._option_string_actions
    unknown = [word.split("=")[0] for word in argv[1:] if word.startswith("-") and word.split("=")[0] not in options]
    return f"{argv[0]}: unknown option(s) {unknown}" if unknown else None


@pytest.mark.parametrize("collect, check, fewest",
                         [(bash_commands, parse_error, 20), (inline_commands, mention_error, 10)],
                         ids=["bash blocks: parsed", "inline spans: known options"])
def test_every_command_is_one_the_parser_takes(collect, check, fewest):
    commands = collect()
    assert len(commands) >= fewest, "the pages' commands were not found"
    failures = [f"{where}: coolingtower {' '.join(argv)}\n    {error}" for where, argv in commands
                if (error := check(argv))]
    assert not failures, "commands the parser refuses:\n" + "\n".join(failures)


def test_the_command_checks_fail_on_what_they_should():
    assert parse_error(["simulate", "--out", "x.csv", "--dayz", "3"]) is not None
    assert parse_error(["simulate", "--out", "x.csv", "--schedule", "weekly"]) is not None
    assert parse_error(["simulat", "--out", "x.csv"]) is not None
    assert parse_error(["simulate", "--out", "x.csv", "--days", "3"]) is None
    assert parse_error(["simulate", "--out", "x.csv", "--load-prof", "chiller"]) is not None  # no abbreviations
    assert shell_commands("A=1 .venv/bin/coolingtower simulate \\\n  --days 2 --out x  # two days\n"
                          "python -c 'x' && coolingtower predict --model m | tee log") == [
        ["simulate", "--days", "2", "--out", "x"], ["predict", "--model", "m"]]
    assert shell_commands("python -c 'a\nb' && coolingtower simulate --out 'x\ny'\ncoolingtower tune") == [
        ["simulate", "--out", "x\ny"], ["tune"]]
    assert shell_commands("for s in rich paper; do for d in 1 2; do coolingtower predict --schedule $s \\\n"
                          "  --out o/${s}-$d-$x; done; done") == [["predict", "--schedule", "rich", "--out", "o/rich-1-$x"]]
    assert parse_error(shell_commands("for s in weekly; do coolingtower predict --model m --schedule $s --out o; done")[0])
    with pytest.raises(ValueError, match="never closed"):
        shell_commands("coolingtower simulate --out 'x\n")
    assert mention_error(["import-log", "--map"]) is None
    assert mention_error(["import-log", "--mapping"]) is not None


# -- Python blocks ---------------------------------------------------------------------------------
def resolve_imports(source: str, where: str) -> None:
    """Every module ``source`` imports is found, and every name it imports from this project's packages
    exists; AssertionError if not. (Other libraries are not imported: TorchRL and skrl alone take 10 s.)"""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                assert importlib.util.find_spec(alias.name) is not None, f"{where}: no module {alias.name!r}"
        elif isinstance(node, ast.ImportFrom) and node.module:
            assert importlib.util.find_spec(node.module) is not None, f"{where}: no module {node.module!r}"
            if node.module.split(".")[0] not in OWN_PACKAGES:
                continue
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert (hasattr(module, alias.name)
                        or importlib.util.find_spec(f"{node.module}.{alias.name}") is not None), \
                    f"{where}: {node.module!r} has no {alias.name!r}"


def prepared_source(block: Block) -> str | None:
    """The source to run (the marker's replacement made), or None for a long block (compile only)."""
    if block.marker is None:
        return block.text
    if block.marker == "long":
        return None
    replace = RUN_WITH.match(block.marker)
    if replace is None:
        raise ValueError(f"{block.where}: unknown docs-test marker {block.marker!r} (docs/guide/README.md)")
    old, new = replace.groups()
    assert old in block.text, f"{block.where}: the marker replaces {old!r}, which the block does not hold"
    return block.text.replace(old, new)


def python_blocks(page: Path) -> list[Block]:
    return [block for block in split_page(page)[0] if block.language == "python"]


@pytest.mark.parametrize("page", [page for page in DOC_PAGES if python_blocks(page)],
                         ids=lambda page: str(page.relative_to(ROOT)))
def test_python_blocks_run(page, tmp_path, monkeypatch):
    """The guide's blocks run; the result pages' blocks (which read results made elsewhere) compile."""
    monkeypatch.chdir(tmp_path)  # blocks that write files write them here
    namespace: dict = {"__name__": "__docs__"}
    for block in python_blocks(page):
        source = prepared_source(block) if page in GUIDE_PAGES else None
        if source is None:
            compile(block.text, block.where, "exec")  # a syntax error fails a long block too
            resolve_imports(block.text, block.where)
            continue
        try:
            exec(compile(source, block.where, "exec"), namespace)  # noqa: S102  (the docs' own examples)
        except Exception as error:
            raise AssertionError(f"{block.where}: the block raised {type(error).__name__}: {error}") from error


# -- the plant page's commands --------------------------------------------------------------------
def plant_script(page: Path = PLANT_PAGE) -> str:
    """The bash blocks of ``page`` (markers applied, long blocks left out) as one script, ``coolingtower``
    this checkout's, stopping at the first failing command (of a pipe too)."""
    sources = [prepared_source(block) for block in split_page(page)[0] if block.language == "bash"]
    return "\n".join(["set -euo pipefail", f'coolingtower() {{ "{sys.executable}" -m coolingtower "$@"; }}',
                      *(source for source in sources if source is not None)])


def test_the_plant_page_runs_on_the_synthetic_plant(tmp_path):
    """docs/guide/own_plant.md from the map template to shadow mode and the closed loop, on the synthetic plant's
    export as the engineer's plant_log.csv and plant_map.toml, each block at its marker's tiny budget."""
    from coolingtower.cli import main

    assert main(["synthetic-plant", "--out", str(tmp_path), "--days", str(PLANT_DAYS)]) == 0
    script = plant_script()
    assert script.count("coolingtower ") >= 6, script
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH"))))}
    result = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=environment, capture_output=True, text=True,
                            timeout=1500)
    assert result.returncode == 0, f"{result.stdout[-2000:]}\n{result.stderr[-4000:]}"
    run_dir = (tmp_path / "runs/plant/train_agent.log").read_text().strip().splitlines()[-1]  # what RUN took
    assert f"\n{run_dir}\n" in result.stdout  # echoed, and the next command ran on it
    assert re.fullmatch(r"runs/plant/agents/logs/td3/CoolingTowerSurrogateLoad-v0_\d+", run_dir), run_dir
    for written in ("template_map.toml", "data/plant.parquet", "runs/plant/calibration/preset.json",
                    "runs/plant/calibration/calibration.png", "runs/plant/phylstm_wf/model.safetensors",
                    f"{run_dir}/CoolingTowerSurrogateLoad-v0.zip", "runs/plant/advise/advise.csv",
                    "runs/plant/advise/advise.png", "runs/plant/closed_loop/totals.csv"):
        assert (tmp_path / written).is_file(), written
    assert run_dir.rpartition("/")[2] in (tmp_path / "runs/plant/closed_loop/totals.csv").read_text()


def test_the_plant_script_stops_at_a_failing_command(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("```bash\ncoolingtower import-log --template m.toml\n```\n\n<!-- docs-test: long -->\n"
                    "```bash\ncoolingtower train-agent --out never\n```\n\n```bash\ncoolingtower import-log "
                    "missing.csv --map m.toml --out x.parquet | tee log.txt\necho reached\n```\n", encoding="utf-8")
    script = plant_script(page)
    assert "train-agent" not in script
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=environment, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode != 0 and "reached" not in result.stdout and (tmp_path / "m.toml").is_file()


def test_the_python_checks_fail_on_what_they_should():
    with pytest.raises(AssertionError, match="has no 'not_a_function'"):
        resolve_imports("from coolingtower_env import not_a_function\n", "here")
    with pytest.raises(AssertionError, match="no module"):
        resolve_imports("import not_a_module_of_ours\n", "here")
    block = Block(ROOT / "README.md", "python", "learn(5)\n", 1, "run with learn(6) -> learn(1)")
    with pytest.raises(AssertionError, match="does not hold"):
        prepared_source(block)


# -- links -----------------------------------------------------------------------------------------
def anchors(page: Path) -> set[str]:
    """GitHub's anchors of the headings of ``page``."""
    headings = [line.lstrip("#").strip() for _, line in split_page(page)[1] if re.match(r"^#{1,6} ", line)]
    return {re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-") for heading in headings}


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The relative links of ``page`` whose file (or heading) does not exist, named relative to ``root``."""
    broken = []
    for number, line in split_page(page)[1]:
        for target in LINK.findall(INLINE_CODE.sub("", line)):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
                continue
            path_text, _, anchor = target.partition("#")
            path = (page.parent / path_text).resolve() if path_text else page
            where = f"{page.relative_to(root)}:{number}: {target}"
            if not path.exists():
                broken.append(where)
            elif anchor and path.suffix == ".md" and anchor not in anchors(path):
                broken.append(f"{where} (no such heading)")
    return broken


def test_every_relative_link_resolves():
    assert len(DOC_PAGES) > 10
    broken = [link for page in DOC_PAGES for link in broken_links(page)]
    assert not broken, "links to nothing:\n" + "\n".join(broken)


def test_the_link_check_fails_on_what_it_should(tmp_path):
    (tmp_path / "there.md").write_text("# A heading's text\n")
    page = tmp_path / "page.md"
    page.write_text("[ok](there.md) [ok](there.md#a-headings-text) [web](https://example.org/x)\n"
                    "[gone](missing.md) ![gone](figures/none.png) [no](there.md#nowhere)\n"
                    "```\n[in a block](ignored.md)\n```\n", encoding="utf-8")
    assert broken_links(page, root=tmp_path) == ["page.md:2: missing.md", "page.md:2: figures/none.png",
                                                 "page.md:2: there.md#nowhere (no such heading)"]


# -- the CLI reference -----------------------------------------------------------------------------
def test_cli_page_lists_the_parsers_options():
    page = cli_reference.CLI_PAGE.read_text(encoding="utf-8")
    assert page == cli_reference.page_with_reference(page), \
        "docs/guide/cli.md differs from the parser's help: run python scripts/cli_reference.py"
    for name in cli_reference.subcommand_parsers(build_parser()):
        assert f"### {name}\n" in page and f"usage: coolingtower {name} " in page


# -- the layout ------------------------------------------------------------------------------------
def test_layout_page_lists_every_package_folder_and_module():
    page = layout_reference.LAYOUT_PAGE.read_text(encoding="utf-8")
    assert page == layout_reference.page_with_reference(page), \
        "docs/guide/layout.md differs from the tree: run python scripts/layout_reference.py"
    for path in sorted(ROOT.glob("*/**/*.py")):
        package = path.relative_to(ROOT).parts[0]
        if package in layout_reference.PACKAGES and path.name != "__init__.py":
            assert f"- `{path.name}`:" in page, f"{path.relative_to(ROOT)} is not on docs/guide/layout.md"

