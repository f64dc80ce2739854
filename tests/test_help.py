"""Every console command's ``--help`` is complete: a description that ends its sentence, and
a help text for every option that does not stop mid-phrase.

The commands: the entry points of pyproject.toml's [project.scripts] and the scripts the
README runs (examples/, benchmarks/). Each ``main`` is called with ``parse_args`` replaced,
so the parser it builds is inspected without running anything.
"""

import argparse
import importlib
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ("examples/paper_table3_study.py", "examples/feed_system.py",
           "examples/duty_cycle.py", "examples/turbine_bypass.py", "benchmarks/speed.py",
           "benchmarks/fmu_memory.py", "benchmarks/study_throughput.py",
           "benchmarks/threads.py", "benchmarks/host_fuzz.py", "benchmarks/mutation.py")
DANGLING = {"a", "an", "and", "as", "at", "by", "for", "from", "in", "of", "on", "or", "the",
            "to", "with"}


def entry_points():
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    section = text.split("[project.scripts]", 1)[1].split("\n[", 1)[0]
    return dict(re.findall(r'^([\w-]+) = "([\w.]+:\w+)"', section, re.M))


class _Captured(Exception):
    def __init__(self, parser):
        self.parser = parser


def parser_of(main, monkeypatch):
    def capture(self, args=None, namespace=None):
        raise _Captured(self)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    with pytest.raises(_Captured) as caught:
        main([])
    return caught.value.parser


def load_main(target):
    if target.endswith(".py"):
        spec = importlib.util.spec_from_file_location(Path(target).stem, ROOT / target)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.main
    module, _, function = target.partition(":")
    return getattr(importlib.import_module(module), function)


def unfinished(text):
    """Why ``text`` reads as stopped mid-sentence, or None."""
    words = text.rstrip().split()
    if not words:
        return "empty"
    if text.rstrip()[-1] in ",;:-(" or words[-1].lower() in DANGLING:
        return f"ends with {words[-1]!r}"
    if text.count("(") != text.count(")"):
        return "unbalanced parentheses"
    return None


COMMANDS = {**entry_points(), **{path: path for path in SCRIPTS}}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_is_complete(command, monkeypatch):
    parser = parser_of(load_main(COMMANDS[command]), monkeypatch)
    description = " ".join((parser.description or "").split())
    assert description.endswith((".", ")")) and not unfinished(description), (
        f"{command}: description {description!r} does not end its sentence")
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        option = max(action.option_strings, key=len) if action.option_strings else action.dest
        help_text = action.help if action.help is not argparse.SUPPRESS else "hidden"
        assert help_text, f"{command} {option}: no help"
        why = unfinished(parser._get_formatter()._expand_help(action))
        assert why is None, f"{command} {option}: help {help_text!r} {why}"
    parser.format_help()  # the %-formatting of every help string works


def test_the_check_catches_a_description_cut_mid_sentence():
    assert unfinished("Build the valve FMU: pythonfmu, then the completed model description, "
                      "the native front and the")
    assert unfinished("varying k holds (x_c")
    assert unfinished("Build the valve FMU, the native front and the documentation.") is None
