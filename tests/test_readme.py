"""The README's Python snippets run as written, each on its own, so that they stay true.

Every ```python block of README.md runs in a fresh namespace (so each must import what it uses), in order, in one
temporary directory (the second loads the model the first saves, as a reader who runs them in turn would). The
README keeps the budgets a user should run; the test shrinks them by replacing the exact text in ``SHRINK``, and
fails if a text is no longer there, so that a changed snippet is not run at full budget unnoticed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"

#: (text in the README, what the test runs instead): budgets only, nothing the snippet does otherwise.
SHRINK = [
    ("model.learn(50_000,", "model.learn(1_500,"),
    ("eval_freq=5_000", "eval_freq=500"),
    ('PPO("MlpPolicy", vec).learn(100_000)', 'PPO("MlpPolicy", vec, n_steps=16, batch_size=32, n_epochs=1).learn(128)'),
    ("episodes=100", "episodes=2"),
]


def snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)


def test_the_readme_has_its_snippets_and_every_budget_to_shrink():
    code = "\n".join(snippets())
    assert len(snippets()) >= 2
    for text, _ in SHRINK:
        assert text in code, f"README snippet changed: {text!r} is gone; update SHRINK in {__file__}"


def test_every_readme_snippet_runs_on_its_own(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for number, code in enumerate(snippets(), 1):
        for text, small in SHRINK:
            code = code.replace(text, small)
        namespace = {"__name__": "__main__"}
        try:
            exec(compile(code, f"README.md python block {number}", "exec"), namespace)
        except Exception as error:  # pragma: no cover - the message is the point
            pytest.fail(f"README.md python block {number} does not run on its own: {error!r}")
    assert (tmp_path / "models" / "adverse_event.zip").is_file()
    assert "success_rate" in capsys.readouterr().out


def readme_commands() -> list[str]:
    """Every ``python benchmarks/X.py ...`` and ``sb3-adverse train|evaluate|render ...`` command the README shows,
    in code blocks (continuation lines joined) and inline code; without usage synopses (``[--algo a|b]``), quoted
    error messages, and the bare names of commands that need a MODEL."""
    text = README.read_text()
    blocks = [b.replace("\\\n", " ") for b in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.DOTALL)]
    inline = [i.replace("\n", " ") for i in re.findall(r"`([^`]+)`", re.sub(r"```.*?```", "", text, flags=re.DOTALL))]
    lines = [line for block in blocks for line in block.splitlines()] + inline
    found = []
    for line in lines:
        found += re.findall(r"(python benchmarks/[a-z_]+\.py.*)", line)
        found += re.findall(r"^\s*(sb3-adverse (?:train|evaluate|render)\b.*)", line)
    mentions = ("sb3-adverse render", "sb3-adverse evaluate")  # prose naming the command, which needs a MODEL
    return sorted({c.strip() for c in found if "[" not in c and "error:" not in c and c.strip() not in mentions})


def test_every_command_the_readme_shows_parses_with_its_scripts_options(benchmark_module):
    import argparse
    import contextlib
    import io
    import shlex

    from sb3_adverse.cli import build_parser

    commands = readme_commands()
    assert len(commands) > 50 and any(c.startswith("sb3-adverse train") for c in commands)
    for command in commands:
        words = []
        for word in shlex.split(command.rstrip(".,;:)")):
            if word in ("&&", "|", ";", ">", "2>&1") or word.startswith("#"):
                break
            words.append(word)
        words = [w for w in words if w != "..."]  # "--seeds 17 ... 26"
        if words[0] == "python":
            parser, argv = benchmark_module(README.parent / words[1]).parser, words[2:]
        else:
            parser, argv = build_parser(), words[1:]
        assert isinstance(parser, argparse.ArgumentParser)
        errors = io.StringIO()
        try:
            with contextlib.redirect_stderr(errors):
                parser.parse_args(argv)
        except SystemExit as stop:
            pytest.fail(f"README command {command!r} does not parse ({stop.code}): {errors.getvalue().strip()}")
