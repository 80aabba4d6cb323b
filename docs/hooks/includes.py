"""MkDocs hook: repository files shown in the site as they are, never copied by hand.

* `<!-- preset: env/arm_reach.yaml -->` in a page becomes that preset file of
  `armjax/configs` as a YAML block, titled with its path.
* The benchmark report, `benchmarks/results/REPORT.md` (written by
  `python benchmarks/report.py`), becomes the page `benchmarks/report.md`,
  with the figures it shows (`benchmarks/results/*.png`) beside it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File

REPO = Path(__file__).resolve().parents[2]
PRESETS = REPO / "armjax" / "configs"
RESULTS = REPO / "benchmarks" / "results"
REPORT_PAGE = "benchmarks/report.md"
PRESET = re.compile(r"<!-- preset: ([\w/.-]+\.yaml) -->")


def on_files(files: Any, config: Any) -> Any:
    report = RESULTS / "REPORT.md"
    if not report.is_file():
        raise FileNotFoundError(f"{report}: run python benchmarks/report.py")
    files.append(File.generated(config, REPORT_PAGE, abs_src_path=str(report)))
    for image in sorted(RESULTS.glob("*.png")):
        files.append(File.generated(config, f"benchmarks/{image.name}", abs_src_path=str(image)))
    return files


def _preset(match: re.Match) -> str:
    path = PRESETS / match.group(1)
    if not path.is_file():
        raise FileNotFoundError(f"preset {match.group(1)}: no {path}")
    text = path.read_text().rstrip("\n")
    return f'```yaml title="armjax/configs/{match.group(1)}"\n{text}\n```'


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    return PRESET.sub(_preset, markdown)
