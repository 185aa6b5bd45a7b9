"""The extras table of docs/research.md is pyproject.toml's [project.optional-dependencies] (names, no versions),
and the README names every extra; no config comment names a client that does not exist."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _name(req: str) -> str:
    return re.split(r"\s*(?:[<>=!~;]|$)", req.strip(), maxsplit=1)[0]


def test_the_extras_table_is_pyprojects():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    doc = (ROOT / "docs" / "research.md").read_text()
    section = doc[doc.index("## Extras"):].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([\w-]+)` \| .* \| ([^|]+) \|$", section, flags=re.M)
    table = {extra: [p.strip() for p in re.split(r",\s*(?![^\[]*\])", packages.strip())] for extra, packages in rows}
    assert table == {extra: [_name(r) for r in reqs] for extra, reqs in extras.items()}
    readme = (ROOT / "README.md").read_text()
    assert [e for e in extras if f"[{e}]" not in readme and f'".[{e}]"' not in readme] == []


def test_no_config_names_the_openai_sdk_as_a_client():
    for p in (ROOT / "conf").rglob("*.yaml"):
        text = p.read_text()
        assert "openai client" not in text and "transport: sdk" not in text, p
