"""The documentation: the MkDocs site builds with warnings as errors, and the README stays short and linked."""

from __future__ import annotations

import dataclasses
import os
import re
import typing
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
README_MAX_LINES = 120


def test_site_builds_strict(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    site = tmp_path / "site"
    config = (site / "configuration" / "index.html").read_text()
    # the reference is generated: the run's root config and the task's nested settings are there
    assert "TrainConfig" in config and "<code>env." in config
    assert (site / "benchmarks" / "report" / "index.html").is_file()
    assert not (site / "hooks").exists()


def test_readme_is_short():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_readme_links_resolve():
    text = README.read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links, "README.md links to nothing"
    missing = []
    for link in links:
        if re.match(r"^[a-z][a-z0-9+.-]*:", link) or link.startswith("#"):
            continue  # a URL or an anchor of the README itself
        path = (ROOT / link.split("#", 1)[0]).resolve()
        if not path.exists():
            missing.append(link)
    assert not missing, f"README.md links to missing files: {missing}"


def test_readme_holds_the_ci_test_command():
    """`.ci/run` runs the README's test command: the two must stay the same text."""
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(ci) if "README's test command" in line)
    command = ci[marker + 1].strip()
    assert command and f"\n{command}\n" in README.read_text()


# a command-line key in the pages: env.success_radius, ppo.hidden, ... (not run.env.config.x, a Python attribute)
_KEY = re.compile(r"(?<![\w.${])((?:env|ppo|curriculum|distributed|action_space|planning|safety)(?:\.[a-z_][a-z0-9_]*)+)(?![\w()])")
_FILES = ("py", "md", "yaml", "json")  # curriculum.py, physics.md: file names


def _pages() -> list[Path]:
    return [README, *sorted((ROOT / "docs").rglob("*.md"))]


def _unknown_key(key: str) -> str | None:
    """The first part of `key` that `TrainConfig` lacks, or None if every part
    is a field; an `env.` key may be a field of any task family's config."""
    from armjax import envs
    from armjax.config import TrainConfig

    head, _, rest = key.partition(".")
    if head == "env" and rest:
        misses = [_unknown_in(family.config, rest) for family in envs.FAMILIES.values()]
        return None if None in misses else misses[0]
    return _unknown_in(TrainConfig, key)


def _unknown_in(node: typing.Any, key: str) -> str | None:
    for part in key.split("."):
        if not dataclasses.is_dataclass(node):
            return None  # a dict-valued setting (reward_scales, options): its keys are the task's
        fields = {f.name for f in dataclasses.fields(node)}
        if part not in fields:
            return part
        hint = typing.get_type_hints(node)[part]
        inner = [a for a in (hint, *typing.get_args(hint)) if dataclasses.is_dataclass(a)]
        node = inner[0] if inner else None
    return None


def test_pages_name_real_settings():
    """Every command-line key the README and the pages write is a field of the
    config (a renamed setting fails here, not in a reader's shell)."""
    stale = {}
    for page in _pages():
        for key in set(_KEY.findall(page.read_text())):
            if key.rsplit(".", 1)[-1] in _FILES:
                continue
            part = _unknown_key(key)
            if part is not None:
                stale.setdefault(key, []).append(str(page.relative_to(ROOT)))
    assert not stale, f"settings the docs name that the config lacks: {stale}"
