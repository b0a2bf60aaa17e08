"""MkDocs hook: one reference page per `qball` subcommand, generated from the argparse parser itself.

`backend.cli.build_parser()` is the one declaration of every command and option; this hook walks it
at build time and writes `commands/<name>.md` (description, usage, a table of the arguments with their
defaults and choices, and the sub-subcommands such as `qball mission export`), then lists the pages
under the nav's "Commands" entry after the hand-written `commands/index.md`.  Nothing is copied by
hand, so the pages cannot drift from `qball COMMAND --help`.
"""
from __future__ import annotations

import argparse
import html
import logging

from mkdocs.structure.files import File

log = logging.getLogger("mkdocs.hooks.cli_reference")

NAV_TITLE = "Commands"          # the nav entry the generated pages are appended to
PAGE_DIR = "commands"

_pages: dict[str, str] = {}     # src uri -> markdown, built in on_config


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _help_of(parser: argparse.ArgumentParser) -> dict[str, str]:
    """The one-line `help=` of each subcommand, as `qball --help` lists it."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def _cell(text: str) -> str:
    """Text for a Markdown table cell: HTML-escaped, pipes and newlines made safe."""
    return html.escape(" ".join(str(text).split())).replace("|", "&#124;")


def _prose(text: str) -> str:
    """Plain text as a Markdown paragraph: HTML-escaped, Markdown's emphasis and code marks taken literally."""
    text = html.escape(" ".join(text.split()))
    for ch in "\\`*_[]":
        text = text.replace(ch, "\\" + ch)
    return text


def _code(text: str) -> str:
    return "<code>" + _cell(text) + "</code>"


def _arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    fmt = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) or action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            metavar = ""
            if action.nargs != 0:
                metavar = " " + fmt._format_args(action, fmt._get_default_metavar_for_optional(action))
            name = ", ".join(_code(o + metavar) for o in action.option_strings)
        else:
            name = _code(fmt._format_args(action, fmt._get_default_metavar_for_positional(action)))
        helptext = fmt._expand_help(action) if action.help else ""
        if action.choices is not None and not isinstance(action.choices, dict) and action.metavar is not None:
            # (without a metavar the name already shows them: {a,b})
            helptext += " (one of: " + ", ".join(str(c) for c in action.choices) + ")"
        default = action.default
        if action.option_strings and action.nargs != 0 and default not in (None, argparse.SUPPRESS, [], ""):
            default_cell = _code(repr(default) if not isinstance(default, str) else default)
        else:
            default_cell = ""
        rows.append(f"| {name} | {_cell(helptext)} | {default_cell} |")
    if not rows:
        return []
    return ["| argument | meaning | default |", "|---|---|---|", *rows, ""]


def _section(parser: argparse.ArgumentParser, title: str, level: int, helpline: str) -> list[str]:
    out = [f"{'#' * level} {title}", ""]
    if helpline:
        out += [_cell(helpline[0].upper() + helpline[1:]) + ".", ""]
    if parser.description:
        if issubclass(parser.formatter_class, argparse.RawDescriptionHelpFormatter):
            out += ["```text", parser.description.strip("\n"), "```", ""]     # laid out by hand (a module docstring)
        else:
            out += [_prose(parser.description), ""]                           # argparse re-wraps it: a paragraph
    out += ["```text", parser.format_usage().strip(), "```", ""]
    out += _arguments_table(parser)
    if parser.epilog:
        out += ["```text", parser.epilog.strip("\n"), "```", ""]
    helps = _help_of(parser)
    for name, sub in _subparsers(parser).items():
        out += _section(sub, f"`{title.strip('`')} {name}`", level + 1, helps.get(name, ""))
    return out


def build_pages() -> dict[str, str]:
    """Markdown of every subcommand's page, keyed by its path under docs/."""
    from backend.cli import build_parser

    root = build_parser()
    helps = _help_of(root)
    pages = {}
    for name, parser in _subparsers(root).items():
        lines = _section(parser, f"`qball {name}`", 1, helps.get(name, ""))
        lines.insert(2, f"*Generated from `backend/commands/{name}.py`'s parser at build time: "
                        f"what `qball {name} --help` says.*\n")
        pages[f"{PAGE_DIR}/{name}.md"] = "\n".join(lines) + "\n"
    return pages


def on_config(config):
    global _pages
    _pages = build_pages()
    for item in config["nav"] or []:
        if isinstance(item, dict) and NAV_TITLE in item:
            entries = item[NAV_TITLE]
            listed = {e if isinstance(e, str) else next(iter(e.values())) for e in entries}
            for uri in _pages:
                if uri not in listed:
                    entries.append({f"qball {uri.rsplit('/', 1)[1][:-3]}": uri})
            break
    else:
        log.warning("no %r entry in the nav: the generated command pages are not listed", NAV_TITLE)
    return config


def on_files(files, config):
    for uri, content in _pages.items():
        if files.get_file_from_path(uri) is not None:
            log.warning("docs/%s exists: the generated page replaces it", uri)
            files.remove(files.get_file_from_path(uri))
        files.append(File.generated(config, uri, content=content))
    return files
