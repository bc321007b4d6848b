"""Sphinx directives of the qpwash documentation, generated from the code itself.

* ``qpwash-cli`` (optional arguments: the command words, e.g. ``ride jsbsim``):
  the usage, description, every argument with its default and help, and the
  epilog of that command, read from :func:`qpwash.cli.build_parser`; without
  arguments, the top-level ``qpwash`` command with its subcommands.
* ``qpwash-backends``: the table that ``qpwash solvers --markdown`` prints,
  from the registry of the installed backends.

A page can so never list an option the parser lacks, or miss one it has.
"""

from __future__ import annotations

import argparse
import contextlib
import io
from collections.abc import Sequence
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive

__all__ = ["command_paths", "find_parser", "setup"]


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def find_parser(words: Sequence[str]) -> argparse.ArgumentParser:
    """The parser of ``qpwash WORDS...`` (``()``: the top-level one)."""
    from qpwash.cli import build_parser

    parser = build_parser()
    for word in words:
        parser = _subcommands(parser)[word]
    return parser


def command_paths() -> list[tuple[str, ...]]:
    """Every command below ``qpwash``, depth first: ``("solve",)``, ..., ``("ride", "jsbsim")``."""
    out: list[tuple[str, ...]] = []

    def walk(parser: argparse.ArgumentParser, prefix: tuple[str, ...]) -> None:
        for name, sub in _subcommands(parser).items():
            out.append((*prefix, name))
            walk(sub, (*prefix, name))

    walk(find_parser(()), ())
    return out


def _table(
    header: Sequence[str], rows: Sequence[Sequence[nodes.Node | str]], widths: Sequence[int]
) -> nodes.table:
    table = nodes.table(classes=["qpwash-table"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for width in widths:
        group += nodes.colspec(colwidth=width)

    def row(cells: Sequence[nodes.Node | str]) -> nodes.row:
        out = nodes.row()
        for cell in cells:
            entry = nodes.entry()
            entry += cell if isinstance(cell, nodes.Node) else nodes.paragraph(text=cell)
            out += entry
        return out

    head = nodes.thead()
    head += row(header)
    body = nodes.tbody()
    for cells in rows:
        body += row(cells)
    group += head
    group += body
    return table


def _argument(action: argparse.Action) -> nodes.paragraph:
    names = ", ".join(action.option_strings) if action.option_strings else (action.metavar or action.dest)
    text = names
    if action.option_strings and action.nargs != 0:
        metavar = action.metavar or action.dest.upper()
        text += f" {metavar}"
    para = nodes.paragraph()
    para += nodes.literal(text=text)
    return para


def _default(action: argparse.Action) -> str:
    if action.required or not action.option_strings:
        return "required"
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS, False):
        return ""
    if isinstance(action.default, list):
        return " ".join(str(v) for v in action.default)
    return str(action.default)


class CliDirective(Directive):
    """``.. qpwash-cli:: [WORD ...]``: the reference of one command, from its parser."""

    optional_arguments = 3
    has_content = False

    def run(self) -> list[nodes.Node]:
        words = tuple(self.arguments)
        parser = find_parser(words)
        formatter = parser._get_formatter()
        out: list[nodes.Node] = [nodes.literal_block(text=parser.format_usage().strip(), language="text")]
        if parser.description:
            out.append(nodes.paragraph(text=parser.description))
        rows = []
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            help_text = formatter._expand_help(action) if action.help else ""
            rows.append([_argument(action), _default(action), help_text])
        if rows:
            out.append(_table(["argument", "default", "meaning"], rows, [25, 12, 63]))
        subs = _subcommands(parser)
        if subs:
            helps = _helps(parser)
            rows = []
            for name in subs:
                cell = nodes.paragraph()
                cell += nodes.literal(text=" ".join(("qpwash", *words, name)))
                rows.append([cell, helps.get(name, "")])
            out.append(_table(["command", "what it does"], rows, [30, 70]))
        if parser.epilog:
            out.append(nodes.paragraph(text=parser.epilog))
        return out


def backend_rows() -> tuple[list[str], list[list[str]]]:
    """The header and rows of ``qpwash solvers --markdown``, as printed by the command."""
    from qpwash.cli import main

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        status = main(["solvers", "--markdown"])
    if status != 0:
        raise RuntimeError(f"qpwash solvers --markdown exited {status}")
    lines = [line for line in buffer.getvalue().splitlines() if line.startswith("|")]
    cells = [[c.strip().strip("`") for c in line.strip("|").split("|")] for line in lines]
    return cells[0], [row for row in cells[2:]]


class BackendsDirective(Directive):
    """``.. qpwash-backends::``: the backend table of the installed registry."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        header, rows = backend_rows()
        styled: list[list[Any]] = []
        for row in rows:
            name = nodes.paragraph()
            name += nodes.literal(text=row[0])
            styled.append([name, *row[1:]])
        widths = [14, 8, 7, 7, 7, 6, 7, 14, 30][: len(header)]
        return [_table(header, styled, widths)]


def setup(app: Any) -> dict[str, Any]:
    """Register the directives."""
    app.add_directive("qpwash-cli", CliDirective)
    app.add_directive("qpwash-backends", BackendsDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
