"""The documentation site (mkdocs.yml) builds strictly, offline, and follows the code.

`mkdocs build --strict` fails on a broken link, a missing anchor, a page left out of the nav or an API
reference that does not resolve.  The built pages must load nothing from another host (the lab has no
internet: no web fonts, no CDN scripts or styles), the command pages must carry every option of
`qball`'s own parser, and every figure in docs/img/ must be shown by some page.
"""
from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

slow = pytest.mark.slow                # the tests of the built site: a strict build with the API reference, 15-30 s

# the attributes through which a page makes the browser fetch something (an <a href> is only a link)
LOADING = {"script": ("src",), "link": ("href",), "img": ("src", "srcset"), "iframe": ("src",), "source": ("src", "srcset"),
           "video": ("src", "poster"), "audio": ("src",), "embed": ("src",), "object": ("data",), "track": ("src",)}
EXTERNAL = re.compile(r"^\s*(?:[a-z][a-z0-9+.-]*:)?//", re.I)          # http://, https://, //host
CSS_URL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])\s*((?:[a-z][a-z0-9+.-]*:)?//[^'")\s]+)""", re.I)


class _Loads(HTMLParser):
    def __init__(self):
        super().__init__()
        self.external: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        self._in_style = tag == "style"
        for name, value in attrs:
            if value is None:
                continue
            if name in LOADING.get(tag, ()):
                urls = [u.strip().split(" ")[0] for u in value.split(",")] if name == "srcset" else [value]
                self.external += [f"<{tag} {name}={u}>" for u in urls if EXTERNAL.match(u)]
            if name == "style":
                self.external += [f"<{tag} style=url({u})>" for u in CSS_URL.findall(value)]

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.external += [f"<style> url({u})" for u in CSS_URL.findall(data)]


def external_loads(html: str) -> list[str]:
    """What an HTML page would fetch from another host."""
    p = _Loads()
    p.feed(html)
    return p.external


def external_css(css: str) -> list[str]:
    return CSS_URL.findall(css)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, "mkdocs build --strict failed (pip install -e '.[docs]'?):\n" + r.stdout[-4000:] + r.stderr[-6000:]
    return out


def test_the_detector_finds_what_a_page_would_fetch_elsewhere():
    """The check below can fail: each way of loading from another host is caught, local ones are not."""
    page = """<html><head>
      <link rel="stylesheet" href="https://fonts.googleapis.com/css?family=Roboto">
      <link rel="preconnect" href="//fonts.gstatic.com">
      <script src="https://unpkg.com/mermaid@10/dist/mermaid.min.js"></script>
      <script src="assets/javascripts/bundle.js"></script>
      <style>@font-face { src: url(https://example.org/f.woff2) }</style>
    </head><body>
      <img src="img/console.png"><img srcset="a.png 1x, http://cdn.example/b.png 2x">
      <a href="https://squidfunk.github.io/mkdocs-material/">a link, not a load</a>
      <div style="background: url('//cdn.example/bg.png')"></div>
    </body></html>"""
    found = external_loads(page)
    assert len(found) == 6, found
    assert not any("bundle.js" in f or "console.png" in f or "squidfunk" in f for f in found)
    assert external_css("a{background:url(../img/x.png)} @import 'https://x.org/y.css';") == ["https://x.org/y.css"]


@slow
def test_the_site_builds_strictly_and_loads_nothing_from_another_host(site):
    pages = sorted(site.rglob("*.html"))
    assert len(pages) > 40
    bad = {str(p.relative_to(site)): found for p in pages if (found := external_loads(p.read_text(encoding="utf-8")))}
    assert not bad, bad
    css_bad = {str(p.relative_to(site)): found for p in site.rglob("*.css") if (found := external_css(p.read_text(encoding="utf-8")))}
    assert not css_bad, css_bad
    # no web font is asked for (theme.font: false): the system's fonts
    assert not [p for p in pages if re.search(r"fonts\.(googleapis|gstatic)\.com", p.read_text(encoding="utf-8"))]
    # what Material's own script would fetch from a CDN or an API if a page gave it the occasion: mermaid from
    # unpkg for a diagram, MathJax for arithmatex math, the repository's facts from GitHub for a repo_url
    occasions = re.compile(r'class="[^"]*\b(mermaid|arithmatex)\b|data-md-component="source"')
    assert not [p.name for p in pages if occasions.search(p.read_text(encoding="utf-8"))]


@slow
def test_every_option_of_every_command_is_on_its_page(site):
    """The command pages are generated from backend/cli.py's parser: nothing of it is missing."""
    import argparse
    from html import unescape

    from backend.cli import build_parser

    def walk(parser, page_text, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    assert f"{path} {name}" in page_text, f"{path} {name}"
                    walk(sub, page_text, f"{path} {name}")
            elif not isinstance(action, argparse._HelpAction) and action.help != argparse.SUPPRESS:
                for opt in action.option_strings:
                    assert opt in page_text, f"{path}: {opt} missing from its page"

    root = build_parser()
    subs = next(a for a in root._actions if isinstance(a, argparse._SubParsersAction))
    assert len(subs.choices) >= 10
    for name, parser in subs.choices.items():
        page = site / "commands" / f"{name}.html"
        assert page.exists(), f"no page for qball {name}"
        walk(parser, unescape(re.sub(r"<[^>]+>", "", page.read_text(encoding="utf-8"))), f"qball {name}")


@slow
def test_every_figure_is_shown_by_a_page(site):
    shown = set()
    for p in site.rglob("*.html"):
        shown |= {Path(src).name for src in re.findall(r'<img[^>]+src="([^"]+)"', p.read_text(encoding="utf-8"))}
    figures = {p.name for p in (ROOT / "docs" / "img").glob("*.png")}
    assert figures and not figures - shown, figures - shown


def _options(parser) -> set[str]:
    """Every --option of a parser and of its sub-subcommands."""
    import argparse

    found = set()
    for action in parser._actions:
        found |= set(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= _options(sub)
    return found


# `qball CMD ... --opt` in prose, a code block or the commands table (`[`qball CMD`](CMD.md) `...``), up to the
# next `qball` or a table's cell bar (` | `; `a|b` inside a code span is not one)
COMMAND_USE = re.compile(r"qball(?:`\]\([a-z]+\.md\) `|\s+)([a-z]+)\b(.*?)(?=qball\s|\s\|(?:\s|$)|$)")


def test_every_option_the_pages_write_is_an_option_of_its_command():
    """The hand-written pages (and the README) name only options the command has: a renamed option fails here."""
    import argparse

    from backend.cli import build_parser

    subs = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    options = {name: _options(p) for name, p in subs.items()}
    used, bad = 0, []
    for page in sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]:
        for i, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            for m in COMMAND_USE.finditer(line):
                if m.group(1) not in options:
                    continue
                for opt in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", m.group(2)):
                    used += 1
                    if opt not in options[m.group(1)]:
                        bad.append(f"{page.relative_to(ROOT)}:{i}: qball {m.group(1)} has no {opt}")
    assert used > 100 and not bad, bad


def test_the_option_check_finds_a_wrong_option():
    m = list(COMMAND_USE.finditer("| [`qball serve`](serve.md) `[--link-role server|client] [--bogus]` | x --nope |"))
    assert [g.group(1) for g in m] == ["serve"] and "--bogus" in m[0].group(2) and "--nope" not in m[0].group(2)


def lists_glued_to_a_paragraph(text: str) -> list[int]:
    """Lines where a list starts right under a paragraph line: GitHub shows a list, MkDocs' Python-Markdown
    runs it into the paragraph (a blank line before the list is what both read alike)."""
    item = re.compile(r"^\s*([-*+]|\d+\.) ")
    lines, fence, found = text.splitlines(), False, []
    for i, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            fence = not fence
        elif not fence and i and item.match(line) and not line.startswith(" "):
            prev = lines[i - 1]
            if prev.strip() and not item.match(prev) and not prev.startswith((" ", "|", "#", "```")):
                found.append(i + 1)
    return found


def test_no_list_is_glued_to_the_paragraph_above():
    assert lists_glued_to_a_paragraph("Why:\n- a\n- b\n") == [2]
    assert lists_glued_to_a_paragraph("Why:\n\n- a\n- b\n## H\n- c\n```\ntext\n- d\n```\n") == []
    bad = {str(p.relative_to(ROOT)): n for p in sorted((ROOT / "docs").rglob("*.md"))
           if (n := lists_glued_to_a_paragraph(p.read_text(encoding="utf-8")))}
    assert not bad, f"add a blank line before these lists: {bad}"


def test_the_readme_test_command_installs_the_docs_and_ci_runs_it():
    """CI (.ci/run) runs the README's test command; its `test` extra brings the docs extra, so this file runs there."""
    from importlib.metadata import requires

    readme = (ROOT / "README.md").read_text()
    assert re.search(r"^python3 -m venv \.venv && \.venv/bin/pip install -e '\.\[test\]' && \.venv/bin/pytest", readme, re.M)
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/pip install -q -e '.[test]'" in ci and ci.rstrip().splitlines()[-1].startswith(".venv/bin/pytest")
    reqs = requires("qball") or []

    def extra(name):
        return {re.split(r"[<>=\[; ]", r)[0] for r in reqs if f'extra == "{name}"' in r}

    assert "qball" in extra("test"), "the test extra must bring the docs extra (qball[docs])"
    assert extra("docs") >= {"mkdocs", "mkdocs-material", "mkdocstrings"}
