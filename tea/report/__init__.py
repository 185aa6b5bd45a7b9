import json
from importlib import resources
from typing import Any


def package_text(*parts: str) -> str:
    """A package-data file of tea.report (templates/..., paper_numbers.json), as text."""
    return resources.files(__name__).joinpath(*parts).read_text(encoding="utf-8")


def script_json(obj: Any) -> str:
    """JSON safe inside a <script> element, also one of type application/json read with JSON.parse: every ``<`` as
    ``\\u003c`` (valid JSON and JavaScript), so no string of the data (``</script>``, ``<!--``) can end the element
    or switch the HTML parser into its script-escape state."""
    return json.dumps(obj, ensure_ascii=False).replace("<", "\\u003c")
