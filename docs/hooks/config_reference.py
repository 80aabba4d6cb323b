"""MkDocs hook: the configuration reference, generated from armjax's config dataclasses.

A page that holds the marker

    <!-- config-reference -->

gets one table per config dataclass in its place: every field's name, type,
default and comment. The dataclasses are found, not listed: every dataclass
named `...Config` defined in an armjax module, and every dataclass nested in
one of them (a field whose type is, or contains, a dataclass), walked with
`dataclasses.fields`. `armjax.config.TrainConfig`, the run's whole config,
comes first, its nested configs under their command-line prefix (`env.`,
`ppo.`, ...). A field's text is its comment: the `#` comment on its line,
and the comment lines right above it, read from the class's source.

    <!-- action-space-options -->

gives the table of action spaces (`armjax.spaces.SPACES`) with each space's
options and their defaults, read off the factories' signatures.
"""

from __future__ import annotations

import ast
import dataclasses
import html
import importlib
import inspect
import io
import logging
import re
import textwrap
import tokenize
import typing
from pathlib import Path
from typing import Any

log = logging.getLogger("mkdocs.hooks.config_reference")

CONFIG_MARKER = "<!-- config-reference -->"
SPACES_MARKER = "<!-- action-space-options -->"
ROOT = "armjax.config.TrainConfig"


# ---------------------------------------------------------------- discovery
def _modules() -> list[Any]:
    """The armjax modules that define a class named `...Config`, imported.

    The sources are read first (with `ast`, no import), so that modules
    without one (the CLIs, the adapters) cost nothing; a module whose
    optional dependency is missing is left out, with a line in the log."""
    import armjax

    root = Path(armjax.__file__).resolve().parent
    out = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        if not any(isinstance(n, ast.ClassDef) and n.name.endswith("Config") for n in tree.body):
            continue
        name = ".".join(("armjax",) + (parts[:-1] if parts[-1] == "__init__" else parts))
        try:
            out.append(importlib.import_module(name))
        except ModuleNotFoundError as e:
            if e.name and e.name.split(".")[0] == "armjax":
                raise
            log.info("config reference: %s skipped (%s not installed)", name, e.name)
    return out


def _qualname(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _nested(hint: Any) -> list[type]:
    """The dataclass types inside a type hint (`X`, `X | None`, `tuple[X, ...]`, ...)."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return [hint]
    return [c for arg in typing.get_args(hint) for c in _nested(arg)]


def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # a hint that does not resolve at run time: no nesting through it
        return {}


def _instance(cls: type) -> Any:
    """`cls()`, the defaults as the code builds them, or None where that fails."""
    try:
        return cls()
    except Exception:
        return None


def config_classes() -> list[tuple[type, str | None, Any]]:
    """(dataclass, its command-line prefix or None, its default instance or
    None), TrainConfig's tree first, then the other config trees by module,
    each class once. A nested config's defaults are those its parent builds
    (`TrainConfig().env`, not `ReachConfig()`), where the parent can be built."""
    roots = []
    for module in _modules():
        for value in vars(module).values():
            if (isinstance(value, type) and dataclasses.is_dataclass(value) and value.__module__ == module.__name__
                    and value.__name__.endswith("Config")):
                roots.append(value)
    roots.sort(key=lambda c: (_qualname(c) != ROOT, c.__module__, c.__qualname__))
    seen: dict[type, tuple[str | None, Any]] = {}

    def walk(cls: type, prefix: str | None, instance: Any) -> None:
        if cls in seen:
            return
        seen[cls] = (prefix, instance)
        hints = _hints(cls)
        for f in dataclasses.fields(cls):
            value = getattr(instance, f.name, None) if instance is not None else None
            for inner in _nested(hints.get(f.name)):
                nested = value if isinstance(value, inner) else _instance(inner)
                walk(inner, None if prefix is None else f"{prefix}{f.name}.", nested)

    for root in roots:
        walk(root, "" if _qualname(root) == ROOT else None, _instance(root))
    return [(cls, prefix, instance) for cls, (prefix, instance) in seen.items()]


# ------------------------------------------------------------------ comments
def field_comments(cls: type) -> dict[str, str]:
    """field name -> its comment: the comment lines right above it, then the
    `#` comment on its own line(s)."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    inline: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            inline[tok.start[0]] = tok.string
    tree = ast.parse(source)
    body = next(n for n in tree.body if isinstance(n, ast.ClassDef)).body
    out = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above = []
        row = node.lineno - 1  # 1-based line above the field
        while row >= 1 and lines[row - 1].strip().startswith("#"):
            above.insert(0, lines[row - 1].strip())
            row -= 1
        own = [inline[r] for r in range(node.lineno, (node.end_lineno or node.lineno) + 1) if r in inline]
        parts = [" ".join(_clean(c) for c in block) for block in (above, own) if block]
        out[node.target.id] = " ".join("; ".join(p.rstrip(" ;") for p in parts if p).split())
    return out


def _clean(comment: str) -> str:
    text = comment.lstrip("#").strip()
    text = re.sub(r"^-{2,}\s*", "", text)  # a section rule "# --- ..." keeps its words
    return re.sub(r"\s*-{2,}$", "", text)


def class_doc(cls: type) -> str:
    """The class's own docstring ('' for dataclasses' generated signature line)."""
    doc = cls.__dict__.get("__doc__") or ""
    if doc.startswith(f"{cls.__name__}("):
        return ""
    return inspect.cleandoc(doc)


# ----------------------------------------------------------------- rendering
def _code(text: str) -> str:
    return f"<code>{html.escape(text)}</code>"


def _prose(text: str) -> str:
    """Comment text as HTML: `backticks` become code, the rest is escaped."""
    parts = re.split(r"`([^`]+)`", text)
    return "".join(_code(p) if i % 2 else html.escape(p) for i, p in enumerate(parts))


def _anchor(cls: type) -> str:
    return "cfg-" + _qualname(cls).replace(".", "-").lower()


_MISSING = object()


def _default(f: dataclasses.Field, instance: Any, python: bool) -> str:
    """The field's default: the instance's value where there is one, else the
    field's own default (or its factory's product)."""
    value = getattr(instance, f.name, _MISSING) if instance is not None else _MISSING
    if value is _MISSING and f.default is not dataclasses.MISSING:
        value = f.default
    elif value is _MISSING and f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        try:
            value = f.default_factory()  # type: ignore[misc]
        except Exception:
            return "(built at run time)"
    elif value is _MISSING:
        return "(required)"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        return f'<a href="#{_anchor(cls)}">{html.escape(cls.__name__)}</a>'
    if isinstance(value, str) and value.startswith("${"):
        return _code(value) + " (set when the config is composed)"
    return _code(repr(value) if python else _yaml(value))


def _yaml(value: Any) -> str:
    """A value as the command line writes it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in value.items()) + "}"
    return str(value)


def _type(f: dataclasses.Field) -> str:
    kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return _code(kind.replace("typing.", ""))


def table(cls: type, prefix: str | None, instance: Any) -> str:
    hints, comments = _hints(cls), field_comments(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        name = f"{prefix}{f.name}" if prefix is not None else f.name
        nested = _nested(hints.get(f.name))
        doc = _prose(comments.get(f.name, ""))
        if nested and not doc:
            doc = "see " + ", ".join(f'<a href="#{_anchor(c)}">{html.escape(c.__name__)}</a>' for c in nested)
        rows.append(f"<tr><td>{_code(name)}</td><td>{_type(f)}</td><td>{_default(f, instance, prefix is None)}</td>"
                    f"<td>{doc}</td></tr>")
    where = (f"on the command line as <code>{html.escape(prefix)}&lt;field&gt;=value</code>" if prefix
             else "on the command line as <code>&lt;field&gt;=value</code>" if prefix == ""
             else "from Python")
    head = [f"### {cls.__name__} {{ #{_anchor(cls)} }}", "",
            f"<p>{_code(_qualname(cls))}, set {where}.</p>"]
    doc = class_doc(cls)
    if doc:
        head.append("".join(f"<p>{_prose(' '.join(p.split()))}</p>" for p in doc.split("\n\n")))
    return "\n".join(head + ["<table>", "<thead><tr><th>field</th><th>type</th><th>default</th><th>meaning</th>"
                             "</tr></thead>", "<tbody>", *rows, "</tbody>", "</table>"])


def reference() -> str:
    classes = config_classes()
    if not any(_qualname(c) == ROOT for c, _, _ in classes):
        raise RuntimeError(f"config reference: {ROOT} not found")
    run = [table(*c) for c in classes if c[1] is not None]
    other = [table(*c) for c in classes if c[1] is None]
    return "\n\n".join(["## The run: `python train.py key=value` { #the-run }", *run,
                        "## Planning, deployment and the other Python APIs { #python-api }", *other])


def action_space_options() -> str:
    from armjax import spaces

    rows = []
    for name, factory in spaces.SPACES.items():
        params = list(inspect.signature(factory).parameters.values())[1:]
        opts = ", ".join(f"{p.name}={_yaml(list(p.default) if isinstance(p.default, tuple) else p.default)}"
                         for p in params) or "(none)"
        rows.append(f"<tr><td>{_code(name)}</td><td>{_code(opts) if params else opts}</td></tr>")
    return "\n".join(["<table>", "<thead><tr><th><code>action_space=</code></th>"
                      "<th>options (<code>action_space.options.&lt;name&gt;=</code>) and defaults</th></tr></thead>",
                      "<tbody>", *rows, "</tbody>", "</table>"])


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    if CONFIG_MARKER in markdown:
        markdown = markdown.replace(CONFIG_MARKER, reference())
    if SPACES_MARKER in markdown:
        markdown = markdown.replace(SPACES_MARKER, action_space_options())
    return markdown
