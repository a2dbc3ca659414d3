"""Every command the docs give works: it runs here, or parses against the real program, or is
listed in EXEMPT with the reason it cannot run on a test machine.

The convention (README.md and docs/*.md): a command to type goes in a ```sh block, one per
line; a trailing backslash continues it, `# …` is a comment, a trailing `&` starts it in the
background. No other shell fence (bash, console, shell) and no `$ ` prompt lines. A ```text
block is a usage synopsis and plain ``` blocks are output; neither is run.

What each command gets:
- `rtp-battery …` is parsed by the real parser (`controller.cli.build_parser`): an unknown
  sub-command, option or value fails. `--help`, `prices import`, `controller check-config`,
  `controller discovery --print` and `report` also run, as processes, in a sandbox that looks
  like the checkout (models/, deploy/, ../shared/data, the minimal config of
  docs/RUN_BY_HAND.md as try/controller.toml and /etc/rtp-battery/controller.toml, an empty
  ledger). The rest (daemons, the network, a real Powerwall, training) are parsed only.
- `python benchmarks/…` is parsed by the script's own argparse (run up to its parse_args and
  stopped there), so a long benchmark's options are checked without running it.
- `make TARGET` runs as `make -n TARGET`.
- `mkdir`, `rm`, `printf … > FILE` on relative paths run in the sandbox.
- `pip install '.[EXTRA]'`: the extra exists in pyproject.toml.
- Anything else must match an EXEMPT entry; an `rtp-battery …` inside an exempt line (after
  `sudo`, in `sh -c '…'`) is still parsed, and every repository path a command names
  (deploy/…, models/…, benchmarks/…) must exist.

Outside ```sh blocks, every `rtp-battery …` in a code span or a synopsis names real
sub-commands and options, every `make …` span a real target, and every `python benchmarks/…`
span parses.
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from controller.cli import build_parser
from controller.stores.ledger import Ledger
from simulator.shared_data import REPO_ROOT, shared_data_dir

PAGES = [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]
_FENCE = re.compile(r"^( *)```(\S*)\n(.*?)^\1```", re.DOTALL | re.MULTILINE)
SHELL_FENCES = {"bash", "console", "shell", "shell-session", "zsh", "terminal"}

EXEMPT: list[tuple[str, str]] = [
    (r"^sudo ", "changes the machine as root (packages, /etc, units, accounts)"),
    (r"^(systemctl|journalctl) ", "needs systemd as PID 1 and an installed unit"),
    (r"^systemd-analyze security ", "tests/deploy/test_deploy_units.py runs it where installed"),
    (r"^mosquitto -c ", "a long-running broker; the tests start the same (tests/conftest.py)"),
    (r"^mosquitto_(sub|pub) ", "talks to a running broker and controller"),
    (r"^curl -s 127\.0\.0\.1:", "scrapes a running daemon's /metrics"),
    (r"^kill %", "stops the background jobs started above in the same shell"),
    (r"^printf .*\| sudo ", "writes a root-owned secrets file from a shell variable"),
    (r"^[A-Z_]+=\$\(", "draws a random password into a shell variable"),
    (r"^python -m pypowerwall register", "pairs with a real Powerwall through Tesla's cloud"),
]
"""Commands not run here, each with why; the rtp-battery commands inside them still parse."""

SANDBOX_PATHS = {"/etc/rtp-battery/controller.toml": "try/controller.toml"}
"""Paths of a live install that the sandbox provides under another name."""

_RUN = {("prices", "import"), ("controller", "check-config"), ("report",)}
_SAFE_SHELL = {"mkdir", "rm", "printf"}
_REPO_PATH = re.compile(r"(?<![\w./-])((?:deploy|models|benchmarks|docs|tests)/[\w./{},*-]+)")
_EMBEDDED = re.compile(r"(?:^|[\s/'\"])rtp-battery(\s[^;&|'\"]*)")


@dataclass(frozen=True)
class Command:
    """One command line of a ```sh block (continuations joined, comment and `&` dropped)."""

    page: str
    line: int
    text: str

    @property
    def argv(self) -> list[str]:
        return shlex.split(self.text)


def _fences(page: Path) -> list[tuple[str, str, int]]:
    """(info string, body, line of the body's first line) of every fenced block."""
    text = page.read_text(encoding="utf-8")
    return [
        (
            m.group(2),
            "\n".join(line[len(m.group(1)) :] for line in m.group(3).split("\n")),
            text.count("\n", 0, m.start()) + 2,
        )
        for m in _FENCE.finditer(text)
    ]


def _strip_comment(line: str) -> str:
    """The line without a shell comment (a `#` at a word's start, outside quotes)."""
    quote = ""
    for i, char in enumerate(line):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def commands(page: Path) -> list[Command]:
    """Every command of the page's ```sh blocks."""
    found = []
    for info, body, first in _fences(page):
        if info != "sh":
            continue
        lines = body.split("\n")
        i = 0
        while i < len(lines):
            start, text = i, lines[i]
            while text.endswith("\\") and i + 1 < len(lines):
                i += 1
                text = text[:-1] + " " + lines[i].strip()
            i += 1
            text = _strip_comment(text).strip()
            text = re.sub(r"\s*&$", "", text)
            if text:
                found.append(Command(page.name, first + start, " ".join(text.split())))
    return found


ALL = [command for page in PAGES for command in commands(page)]


def _prose(page: Path) -> str:
    """The page without its fenced blocks, lines joined (a code span may wrap)."""
    return _FENCE.sub("", page.read_text(encoding="utf-8")).replace("\n", " ")


def _script_spans(page: Path) -> list[str]:
    return re.findall(r"`((?:\.venv/bin/)?python benchmarks/[^`]+)`", _prose(page))


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _walk(argv: list[str]) -> tuple[argparse.ArgumentParser, list[str], list[str]]:
    """The (sub)parser `rtp-battery ARGV` reaches, the sub-command words, and the rest."""
    parser, words, rest = build_parser(), [], list(argv)
    while rest and rest[0] in _subcommands(parser):
        words.append(rest[0])
        parser = _subcommands(parser)[rest.pop(0)]
    return parser, words, rest


def names_problem(span: str) -> str | None:
    """Why a mention `rtp-battery …` (a synopsis, a code span) names no real command, or None."""
    parser, words, rest = _walk(span.split()[1:])
    if _subcommands(parser) and rest and not rest[0].startswith("-"):
        return f"{span!r}: no sub-command {rest[0]!r} after {words}"
    for option in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", " ".join(rest)):
        if option not in parser._option_string_actions:
            return f"{span!r}: `rtp-battery {' '.join(words)}` has no option {option}"
    return None


def parse_problem(argv: list[str]) -> str | None:
    """Why the real parser refuses `rtp-battery ARGV`, or None."""
    parser, _, _ = _walk(argv)
    try:
        build_parser().parse_args(argv)
    except SystemExit as exit_:
        if exit_.code != 0:
            return f"rtp-battery {shlex.join(argv)}: refused by the parser (exit {exit_.code})"
    if _subcommands(parser):
        return f"rtp-battery {shlex.join(argv)}: a group, not a command"
    return None


_PARSE_ONLY = """
import argparse, contextlib, io, json, runpy, sys
class Parsed(Exception):
    pass
depth = [0]
def stop_after(original):
    def parse(self, *args, **kwargs):
        depth[0] += 1
        try:
            result = original(self, *args, **kwargs)
        finally:
            depth[0] -= 1
        if depth[0] == 0:
            raise Parsed
        return result
    return parse
for name in ("parse_args", "parse_known_args"):
    setattr(argparse.ArgumentParser, name, stop_after(getattr(argparse.ArgumentParser, name)))
verdicts = []
for argv in json.load(sys.stdin):
    sys.argv, err = argv, io.StringIO()
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            runpy.run_path(argv[0], run_name="__main__")
        verdicts.append("the script finished without parsing its arguments")
    except Parsed:
        verdicts.append("")
    except SystemExit as exit_:
        verdicts.append("" if exit_.code in (0, None) else err.getvalue().strip()[-300:])
print(json.dumps(verdicts))
"""
"""Runs each script up to its argparse parse and stops there: "" when the arguments parse."""


def _script_problems(argvs: list[list[str]]) -> dict[tuple[str, ...], str | None]:
    """Each `python benchmarks/X.py ARGS` parsed by the script's own argparse, in one process."""
    problems: dict[tuple[str, ...], str | None] = {}
    runnable = []
    for argv in argvs:
        if (REPO_ROOT / argv[1]).is_file():
            runnable.append(argv)
        else:
            problems[tuple(argv)] = f"{argv[1]}: no such script"
    proc = subprocess.run(
        [sys.executable, "-c", _PARSE_ONLY],
        input=json.dumps([[str(REPO_ROOT / a[1]), *a[2:]] for a in runnable]),
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    for argv, verdict in zip(runnable, json.loads(proc.stdout), strict=True):
        problems[tuple(argv)] = f"{shlex.join(argv)}: {verdict}" if verdict else None
    return problems


def _is_script(argv: list[str]) -> bool:
    return argv[0] in ("python", ".venv/bin/python") and argv[1:2] != [] and argv[1].endswith(".py")


@functools.cache
def _documented_script_problems() -> dict[tuple[str, ...], str | None]:
    """The verdicts of every script command the docs give, parsed once for the whole module."""
    argvs = [c.argv for c in ALL if _is_script(c.argv)]
    argvs += [shlex.split(span) for page in PAGES for span in _script_spans(page)]
    return _script_problems(argvs)


def script_problem(argv: list[str]) -> str | None:
    """Why `python benchmarks/X.py ARGS` does not parse against the script's own argparse."""
    known = _documented_script_problems()
    return known[tuple(argv)] if tuple(argv) in known else _script_problems([argv])[tuple(argv)]


def make_problem(targets: list[str]) -> str | None:
    """Why `make TARGETS` would not run (`make -n`), or None."""
    proc = subprocess.run(
        ["make", "-n", "-C", str(REPO_ROOT), *targets],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    return None if proc.returncode == 0 else f"make {' '.join(targets)}: {proc.stderr.strip()}"


def paths_problem(text: str) -> str | None:
    """A repository path the command names that does not exist, or None."""
    for found in _REPO_PATH.findall(text):
        path = found.rstrip(".,")
        head, _, tail = path.partition("{")
        variants = [head + v + tail.partition("}")[2] for v in tail.partition("}")[0].split(",")]
        for variant in variants if tail else [path]:
            if not glob.glob(str(REPO_ROOT / variant)):
                return f"{text!r}: no {variant} in the repository"
    return None


def _config_block() -> str:
    page = (REPO_ROOT / "docs" / "RUN_BY_HAND.md").read_text(encoding="utf-8")
    (config,) = re.findall(r"```toml\n(.*?)```", page, re.DOTALL)
    return str(config)


def make_sandbox(root: Path) -> Path:
    """A directory that looks like the checkout, with ../shared/data and a small install."""
    checkout = root / "checkout"
    (checkout / "try" / "state").mkdir(parents=True)
    for name in ("models", "deploy", "benchmarks"):
        (checkout / name).symlink_to(REPO_ROOT / name)
    (root / "shared").mkdir()
    if shared_data_dir().is_dir():
        (root / "shared" / "data").symlink_to(shared_data_dir().resolve())
    (checkout / "try" / "controller.toml").write_text(_config_block())
    Ledger(checkout / "try" / "state" / "ledger.sqlite3").close()
    return checkout


def run_rtp_battery(argv: list[str], sandbox: Path) -> str | None:
    """Run `rtp-battery ARGV` in the sandbox; why it failed, or None."""
    argv = [SANDBOX_PATHS.get(arg, arg) for arg in argv]
    if "--comed-raw" in argv and not Path(sandbox, argv[argv.index("--comed-raw") + 1]).exists():
        pytest.skip(f"parsed; not run: no shared data at {shared_data_dir()}")
    env = {k: v for k, v in os.environ.items() if not k.startswith("RTP_BATTERY_")}
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", *argv],
        cwd=sandbox, env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    if proc.returncode != 0:
        return f"rtp-battery {shlex.join(argv)} exited {proc.returncode}: {proc.stderr[-500:]}"
    return None


def _runs_here(words: list[str], argv: list[str]) -> bool:
    return (
        "--help" in argv
        or tuple(words) in _RUN
        or (words == ["controller", "discovery"] and "--print" in argv)
    )


def _safe_shell_problem(command: Command, sandbox: Path) -> str | None:
    """Run a plain file operation on relative paths in the sandbox."""
    argv = command.argv
    if re.search(r"[|;&`$<]", command.text.replace("\\n", "")):
        return f"{command.text!r}: only plain file operations run here"
    if any(a.startswith(("/", "~")) or ".." in a for a in argv[1:] if not a.startswith("-")):
        return f"{command.text!r}: runs here only on relative paths inside the checkout"
    proc = subprocess.run(
        ["bash", "-c", command.text],
        cwd=sandbox, capture_output=True, text=True, timeout=10, check=False,
    )  # fmt: skip
    return None if proc.returncode == 0 else f"{command.text!r}: {proc.stderr.strip()}"


def _extra_problem(command: Command) -> str | None:
    extras = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    for extra in re.findall(r"\.\[([\w,-]+)\]", command.text):
        missing = [name for name in extra.split(",") if name not in extras]
        if missing:
            return f"{command.text!r}: pyproject.toml has no extra {missing}"
    return None


def exemption(command: Command) -> str | None:
    """The reason the command is not run here, or None."""
    return next((why for pattern, why in EXEMPT if re.search(pattern, command.text)), None)


def check(command: Command, sandbox: Path) -> str | None:
    """Run or parse the command; why it fails, or None."""
    argv = command.argv
    problem = paths_problem(command.text)
    if problem:
        return problem
    if argv[0] == "rtp-battery":
        problem = parse_problem(argv[1:])
        _, words, _ = _walk(argv[1:])
        if problem or not _runs_here(words, argv):
            return problem
        return run_rtp_battery(argv[1:], sandbox)
    if _is_script(argv):
        return script_problem(argv)
    if argv[0] == "make":
        return make_problem(argv[1:])
    if argv[:2] == ["pip", "install"] and len(argv) == 3 and argv[2].startswith(".["):
        return _extra_problem(command)
    if exemption(command) is not None:
        for match in _EMBEDDED.finditer(command.text):
            inner = match.group(1).split()
            if inner and (inner[0] in _subcommands(build_parser()) or inner[0].startswith("-")):
                problem = parse_problem(inner)
                if problem:
                    return problem
        return None
    if argv[0] in _SAFE_SHELL:
        return _safe_shell_problem(command, sandbox)
    return (
        f"{command.text!r} neither runs here nor is exempt: give tests/test_docs_commands.py "
        "a way to run or parse it, or an EXEMPT entry with the reason"
    )


@pytest.mark.parametrize("command", ALL, ids=[f"{c.page}:{c.line}" for c in ALL])
def test_every_command_runs_parses_or_is_exempt(command: Command, tmp_path: Path) -> None:
    problem = check(command, make_sandbox(tmp_path))
    assert problem is None, f"{command.page} line {command.line}: {problem}"


def test_the_docs_have_commands_of_every_kind() -> None:
    programs = {c.argv[0] for c in ALL}
    assert {"rtp-battery", "make", "python", "sudo"} <= programs
    assert sum(1 for c in ALL if c.page == "README.md") >= 3


def test_every_exemption_is_used() -> None:
    unused = [p for p, _ in EXEMPT if not any(re.search(p, c.text) for c in ALL)]
    assert not unused, f"EXEMPT entries no command needs: {unused}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_commands_follow_the_one_convention(page: Path) -> None:
    wrong = []
    for info, body, first in _fences(page):
        if info in SHELL_FENCES:
            wrong.append(f"line {first - 1}: ```{info}: commands go in ```sh blocks")
        for offset, line in enumerate(body.split("\n")):
            if line.startswith("$ "):
                wrong.append(f"line {first + offset}: no `$ ` prompts; put the command in ```sh")
            elif info not in ("sh", "text") and re.match(r"(rtp-battery|make|sudo|python) ", line):
                wrong.append(f"line {first + offset}: a command outside ```sh: {line[:60]!r}")
    assert not wrong, f"{page.name}: {wrong}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_command_mentioned_names_real_commands_and_options(page: Path) -> None:
    mentions = re.findall(r"`(rtp-battery [^`]+)`", _prose(page))
    for info, body, _ in _fences(page):
        if info == "text":
            mentions += [line for line in body.split("\n") if line.startswith("rtp-battery ")]
    found = [names_problem(mention) for mention in mentions]
    found += [make_problem([t]) for t in re.findall(r"`make ([a-z][a-z-]*)`", _prose(page))]
    found += [script_problem(shlex.split(span)) for span in _script_spans(page)]
    problems = [p for p in found if p]
    assert not problems, f"{page.name}: {problems}"


PLANTED = [
    "rtp-battery controller --no-such-flag",
    "rtp-battery controller run --no-such-flag",
    "rtp-battery controller start --config try/controller.toml",
    "rtp-battery report --config /etc/rtp-battery/controller.toml --since 2026-13-45x --nope",
    "python benchmarks/replay_speed.py --no-such-flag",
    "make no-such-target",
    "frobnicate --all",
    "sudo cp deploy/no-such.service /etc/systemd/system/",
    "sudo sh -c 'exec rtp-battery controller run --no-such-flag'",
    "rm -r ../outside-the-checkout",
]
"""Commands that must fail the check: gone options and sub-commands, unknown programs."""


def test_a_bad_command_planted_in_a_copy_of_a_doc_fails_the_check(tmp_path: Path) -> None:
    copy = tmp_path / "OPERATIONS.md"
    real = (REPO_ROOT / "docs" / "OPERATIONS.md").read_text(encoding="utf-8")
    copy.write_text(real + "\n```sh\n" + "\n".join(PLANTED) + "\n```\n", encoding="utf-8")
    planted = [c for c in commands(copy) if c.text in PLANTED]
    assert [c.text for c in planted] == PLANTED
    sandbox = make_sandbox(tmp_path / "sandbox")
    passed = [c.text for c in planted if check(c, sandbox) is None]
    assert not passed, f"planted commands the check let through: {passed}"
    assert names_problem("rtp-battery controller decide-once --no-such-flag") is not None
    assert shutil.which("make") is not None
