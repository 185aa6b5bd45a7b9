"""`--help` alone prints the app's help template without composing the config (tea.runtime.config.static_help):
the same text Hydra renders, for run.py and tea-finetune; a template with Hydra's $-placeholders goes to Hydra."""

from __future__ import annotations

import subprocess
import sys

from tea.runtime.config import static_help
from tests.conftest import CONF_DIR

ROOT = CONF_DIR.parent


def hydra_rendered(*argv: str) -> str:
    # an override beside --help takes Hydra's own path (compose, then render the template)
    p = subprocess.run([sys.executable, *argv, "--help", "hydra.job.name=help"], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_the_static_help_is_what_hydra_renders_for_both_apps(run_py_help):
    assert static_help(str(CONF_DIR), "config") + "\n" == run_py_help == hydra_rendered(str(ROOT / "run.py"))
    assert static_help(str(CONF_DIR), "finetune") + "\n" == hydra_rendered("-m", "tea.finetune")
    assert static_help("pkg://tea.conf", "config") == static_help(str(CONF_DIR), "config")  # the wheel's conf


def test_a_template_with_hydra_placeholders_is_left_to_hydra(tmp_path):
    (tmp_path / "hydra" / "help").mkdir(parents=True)
    (tmp_path / "app.yaml").write_text("defaults:\n  - override hydra/help: mine\n")
    (tmp_path / "hydra" / "help" / "mine.yaml").write_text("template: |\n  groups: $APP_CONFIG_GROUPS\n")
    assert static_help(str(tmp_path), "app") is None
    (tmp_path / "hydra" / "help" / "mine.yaml").write_text("header: hi\ntemplate: |\n  ${hydra.help.header} there\n")
    assert static_help(str(tmp_path), "app") == "hi there\n"
    (tmp_path / "app.yaml").write_text("defaults:\n  - _self_\n")  # no help of its own: Hydra's default help
    assert static_help(str(tmp_path), "app") is None
