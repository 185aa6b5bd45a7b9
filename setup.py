"""Packages for setuptools (the rest is in pyproject.toml).

The Hydra configs stay in the top-level ``conf/`` (the layout users know) and are also shipped inside the wheel
as the package ``tea.conf``, so ``tea-run`` from a wheel finds them through Hydra's ``pkg://tea.conf``.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["tea", "tea.*"]) + ["tea.conf"],
    package_dir={"tea.conf": "conf"},
    package_data={"tea": ["method/prompts/*.txt", "report/templates/*", "report/paper_numbers.json",
                          "data/synth/*.json"],
                  "tea.conf": ["*.yaml", "**/*.yaml"]},
    include_package_data=False,
)
