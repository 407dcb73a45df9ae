"""The READMEs' parameter tables, generated from the parameters the nodes declare.

A README marks where a node's table goes::

    <!-- parameters: decoder_node.decoder_node:_PARAMS -->
    (generated table)
    <!-- end parameters -->

``module:attribute`` names the mapping the node passes to :func:`bci_common.parameters.declare_parameters`
(or a function returning it). Run::

    python -m bci_common.paramdoc            # rewrite the tables of every README of the repository
    python -m bci_common.paramdoc --check    # exit 1, naming the README and node, when a table differs

A test runs the check, so a table never drifts from the code.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
from pathlib import Path

from .parameters import parameter_specs

__all__ = ["parameter_table", "render_readme", "readme_paths", "main"]

_BLOCK = re.compile(r"(<!-- parameters: (?P<ref>[\w.]+:\w+) -->\n)(?P<body>.*?)(<!-- end parameters -->)", re.S)


def _fmt_default(value) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, (list, tuple)):
        items = [_fmt_default(v).strip("`") for v in value]
        if len(items) > 8:  # channel lists: the ends and the count
            return "`[" + ", ".join(items[:3]) + ", ..., " + items[-1] + f"]` ({len(items)})"
        return "`[" + ", ".join(items) + "]`"
    return f"`{value!r}`"


def _load(ref: str):
    module, _, attr = ref.partition(":")
    obj = getattr(importlib.import_module(module), attr)
    return obj() if callable(obj) else obj


def parameter_table(params) -> str:
    """A Markdown table (parameter, type, default, unit, allowed values, meaning) of a node's parameter mapping."""
    rows = ["| parameter | type | default | unit | allowed | meaning |", "|---|---|---|---|---|---|"]
    for s in parameter_specs(params):
        meaning = s.description.replace("|", "\\|").replace("\n", " ")
        allowed = s.allowed.replace("|", "\\|") or "-"
        rows.append(f"| `{s.name}` | {s.type} | {_fmt_default(s.default)} | {s.unit or '-'} | {allowed} | {meaning} |")
    return "\n".join(rows) + "\n"


def render_readme(text: str) -> str:
    """`text` with every marked parameter table regenerated."""
    return _BLOCK.sub(lambda m: m.group(1) + parameter_table(_load(m.group("ref"))) + m.group(4), text)


def readme_paths(root: Path) -> list[Path]:
    """The root README and every package's README under src/."""
    root = Path(root)
    return [p for p in [root / "README.md", *sorted((root / "src").glob("*/README.md"))] if p.is_file()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bci_common.paramdoc", description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path.cwd(), help="repository root (default: the current folder)")
    ap.add_argument("--check", action="store_true", help="only check; exit 1 when a table differs")
    args = ap.parse_args(argv)
    stale = []
    for path in readme_paths(args.root):
        text = path.read_text()
        new = render_readme(text)
        if new != text:
            refs = [m.group("ref") for m in _BLOCK.finditer(text)
                    if m.group(2) != parameter_table(_load(m.group("ref")))]
            stale.append(f"{path}: {', '.join(refs)}")
            if not args.check:
                path.write_text(new)
    if stale and args.check:
        print("parameter tables differ from the declared parameters (run python -m bci_common.paramdoc):\n  "
              + "\n  ".join(stale), file=sys.stderr)
        return 1
    for line in stale:
        print(f"rewrote {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
