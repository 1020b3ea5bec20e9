"""The commands the documentation gives to reproduce its results are commands this version accepts.

Every ``fluidbed`` command in README.md, benchmarks/RESULTS.md and docs/ (in shell blocks and in
inline code) parses with the CLI's own parser; a config it names under ``configs/`` exists and loads,
and its ``--set`` overrides name config keys with values the config accepts. Every
``python benchmarks/SCRIPT.py`` command names a script that exists, and each ``--option`` it passes is
one the script defines. Nothing is run: a renamed option, a removed config or a misspelt key in a
documented command fails here instead of in a reader's shell.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from fluidbed_jax.cli import _parse_overrides, _parse_sets, build_parser
from fluidbed_jax.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", ROOT / "benchmarks" / "RESULTS.md", *sorted((ROOT / "docs").rglob("*.md"))]
_STOP = {">", ">>", "2>", "2>&1", "|", "&&", ";", "&", "||"}
_INLINE = re.compile(r"`((?:fluidbed|python benchmarks/)[^`]*)`")


def _lines():
    """(file, line, inline) for each documented command: shell blocks with continuations joined, and
    inline code (which may name a command without its arguments)."""
    for path in DOCS:
        text = path.read_text()
        for block in re.findall(r"```(?:bash|sh)\n(.*?)```", text, re.S):
            for line in re.sub(r"\\\n\s*", " ", block).splitlines():
                yield path, line, False
        prose = re.sub(r"```.*?```", "", text, flags=re.S)
        for code in _INLINE.findall(re.sub(r"\s*\n\s*", " ", prose)):
            yield path, code, True


def _commands(program: str):
    """(where, argv after ``program``) of each documented invocation of ``program``."""
    out = []
    for path, line, inline in _lines():
        try:
            words = shlex.split(line, comments=True)
        except ValueError:  # an unbalanced quote in prose code: not a command
            continue
        for i, w in enumerate(words):
            if w == program:
                argv = []
                for a in words[i + 1:]:
                    if a in _STOP or a.startswith((">", "2>")):
                        break
                    argv.append(a)
                out.append((f"{path.relative_to(ROOT)}: {line.strip()}", argv, inline))
                break
    return out


def _placeholder(arg: str) -> bool:
    """A name the text stands in for (CONFIG, RUN.h5, A.json, S, a|b) or a brace or glob pattern."""
    return arg.isupper() or bool(re.search(r"[{}*|$]|\.\.\.|^[A-Z][A-Z_0-9]*\.", arg.split("=")[-1]))


FLUIDBED = _commands("fluidbed")
SCRIPTS = [c for c in _commands("python") if c[1] and c[1][0].startswith("benchmarks/")]


def test_the_documentation_gives_commands():
    """The scan finds the documented commands (a change of the docs' format would otherwise pass)."""
    assert len(FLUIDBED) > 100 and len(SCRIPTS) > 60
    subcommands = {argv[0] for _, argv, _ in FLUIDBED if argv}
    assert {"run", "plan", "analyze", "calibrate", "validate"} <= subcommands


@pytest.mark.parametrize("where,argv,inline", FLUIDBED, ids=range(len(FLUIDBED)))
def test_documented_fluidbed_command(where, argv, inline, capsys):
    if not argv or argv[0] in ("-h", "--help"):
        return
    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        err = capsys.readouterr().err.strip().splitlines()[-1]
        if any(_placeholder(a) for a in argv) or (inline and "are required" in err):
            return  # a template (--seed S), or prose naming a command without its arguments
        pytest.fail(f"{where}\n  does not parse: {err}")
    config = getattr(args, "config", None)
    if not config or _placeholder(config) or not config.startswith("configs/"):
        return
    assert (ROOT / config).is_file(), f"{where}\n  names {config}, which is not in configs/"
    cfg = load_config(ROOT / config)
    try:
        if args.command == "sweep":
            for key, values in _parse_sets(args.set).items():
                cfg.replace({key: values[0]})
        elif getattr(args, "set", None):
            cfg.replace(_parse_overrides(args.set))
    except ConfigError as exc:
        if "'runs/" in str(exc) and "not found" in str(exc):
            return  # a file an earlier command of the same text writes
        pytest.fail(f"{where}\n  --set is refused: {exc}")


@pytest.mark.parametrize("where,argv,inline", SCRIPTS, ids=range(len(SCRIPTS)))
def test_documented_benchmark_command(where, argv, inline):
    script = ROOT / argv[0]
    assert script.is_file(), f"{where}\n  names {argv[0]}, which does not exist"
    source = script.read_text()
    for a in argv[1:]:
        if a.startswith("--"):
            name = a.split("=", 1)[0]
            assert f'"{name}"' in source or f"'{name}'" in source, f"{where}\n  {argv[0]} has no option {name}"
