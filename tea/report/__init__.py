from importlib import resources


def package_text(*parts: str) -> str:
    """A package-data file of tea.report (templates/..., paper_numbers.json), as text."""
    return resources.files(__name__).joinpath(*parts).read_text(encoding="utf-8")
